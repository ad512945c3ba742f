"""Per-pixel targets: masks carried with their images through resize, crop and flip, never interpolated or cast;
batched by TaskEnv's streams with their images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from PIL import Image
from torch.utils.data import Dataset

from domadapt.data.transforms import augment, carry_target, resize_target
from domadapt.tasks import NATIVE, TaskEnv


def coded(h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """An image whose pixel (r, c) holds the code r * w + c, and the mask of the same codes (int64): after any
    crop and flip applied to both, the mask must still equal the image's codes pixel for pixel."""
    codes = torch.arange(h * w, dtype=torch.long).reshape(h, w)
    return codes.double().unsqueeze(0), codes


@pytest.mark.parametrize("shape", [(12, 16), (7, 5), (480, 640)])
@pytest.mark.parametrize("size", [(6, 8), (24, 10), (12, 16), 9, (96, 128), (275, 333)])
def test_resize_target_is_nearest_exact_like_opencv_and_pil(shape, size):
    mask = torch.randint(0, 9, shape, dtype=torch.long)
    out = resize_target(mask, size)
    h, w = (size, size) if isinstance(size, int) else size
    expected = cv2.resize(mask.numpy().astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST_EXACT)
    assert out.dtype == torch.long and out.shape == (h, w)
    assert np.array_equal(out.numpy(), expected)
    # Distinct codes show the sampled positions themselves, ties at pixel borders included.
    codes = torch.arange(shape[0] * shape[1], dtype=torch.int32).reshape(shape)
    pil = Image.fromarray(codes.numpy()).resize((w, h), Image.NEAREST)
    assert np.array_equal(resize_target(codes, size).numpy(), np.array(pil))
    # Values are copied, never interpolated: only ids of the input appear.
    assert set(out.unique().tolist()) <= set(mask.unique().tolist())


def test_resize_target_keeps_any_dtype_and_leading_dims():
    mask = torch.randint(0, 255, (2, 3, 10, 10), dtype=torch.uint8)
    out = resize_target(mask, (5, 5))
    assert out.dtype == torch.uint8 and out.shape == (2, 3, 5, 5)
    assert torch.equal(out, mask[..., 1::2, 1::2])  # a halving takes the pixels under centres 1, 3, 5, ...
    assert resize_target(mask, None) is mask
    with pytest.raises(ValueError, match=r"\(\.\.\., H, W\); got shape \(4,\)"):
        resize_target(torch.zeros(4), (2, 2))


def test_augment_carries_the_mask_through_the_same_crop_and_flip():
    image, mask = coded(20, 30)
    flips = set()
    for seed in range(12):
        g = torch.Generator().manual_seed(seed)
        x, m = augment(image, (20, 30), (8, 12), True, g, target=mask)
        assert x.shape == (1, 8, 12) and m.shape == (8, 12) and m.dtype == torch.long
        assert torch.equal(x[0].long(), m)  # the same pixels, the same order
        flips.add(bool(m[0, 0] > m[0, -1]))
    assert flips == {True, False}  # both flipped and unflipped draws were seen


def test_augment_resizes_masks_by_nearest_neighbour_only():
    image = torch.rand(3, 16, 16)
    mask = torch.randint(0, 9, (16, 16), dtype=torch.long)
    g = torch.Generator().manual_seed(0)
    _, m = augment(image, (32, 32), (32, 32), False, g, target=mask)
    assert torch.equal(m, mask.repeat_interleave(2, 0).repeat_interleave(2, 1))


def test_carrying_a_target_draws_the_same_images_as_before():
    image = torch.rand(3, 24, 24)
    for seed in range(5):
        plain = augment(image, 30, 20, True, torch.Generator().manual_seed(seed))
        with_mask, _ = augment(image, 30, 20, True, torch.Generator().manual_seed(seed),
                               target=torch.zeros(24, 24, dtype=torch.long))
        assert torch.equal(plain, with_mask)


def test_targets_of_other_kinds_pass_unchanged_and_dicts_carry_their_masks():
    image, mask = coded(10, 10)
    g = torch.Generator().manual_seed(3)
    target = {"mask": mask, "frame": 4, "name": "a.png", "position": torch.tensor([1.5, 2.5], dtype=torch.float64)}
    x, t = augment(image, (10, 10), (6, 6), True, g, target=target)
    assert torch.equal(x[0].long(), t["mask"])
    assert t["frame"] == 4 and t["name"] == "a.png" and t["position"].tolist() == [1.5, 2.5]
    for plain in (3, None, "b.png"):
        _, out = augment(image, 10, 6, True, torch.Generator().manual_seed(0), target=plain)
        assert out == plain


def test_a_mask_of_another_size_than_its_image_is_refused():
    with pytest.raises(ValueError, match=r"target of shape \(9, 10\) does not match its image of size 10x10"):
        augment(torch.rand(1, 10, 10), 10, 8, False, torch.Generator(), target=torch.zeros(9, 10))
    with pytest.raises(ValueError, match="does not match"):
        carry_target({"m": torch.zeros(3, 4)}, (4, 3), lambda m: m)


class MaskItems(Dataset):
    """Items (coded image in [0, 1], coded int64 mask) of 12 x 16."""

    def __init__(self, n: int):
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        codes = torch.arange(12 * 16, dtype=torch.long).reshape(12, 16) + i
        return (codes.float() / 1000.0).unsqueeze(0), {"mask": codes, "index": i}


def make_env(**kw) -> TaskEnv:
    class Double(torch.nn.Module):
        def encode(self, x, domain):
            return 2 * x
    kw = {"image_size": (6, 8), "channels": 1, "batch_size": 2, **kw}
    return TaskEnv(method=Double(), method_name="double", source=None, target=None, device=torch.device("cpu"),
                   **kw)


def test_batches_with_targets_resize_masks_with_their_images():
    env = make_env()
    chunks = list(env.batches(MaskItems(3), with_targets=True))
    assert [c[0].shape for c in chunks] == [(2, 1, 6, 8), (1, 1, 6, 8)]
    masks = torch.cat([t["mask"] for _, t in chunks])
    assert masks.shape == (3, 6, 8) and masks.dtype == torch.long
    expected = resize_target(torch.arange(12 * 16).reshape(12, 16), (6, 8))
    for i in range(3):
        assert torch.equal(masks[i], expected + i)
    assert torch.cat([t["index"] for _, t in chunks]).tolist() == [0, 1, 2]


def test_encoded_with_targets_at_native_size():
    env = make_env()
    (x, t), (x2, t2) = list(env.encoded(MaskItems(4), "A", size=NATIVE, with_targets=True))
    assert x.shape == (2, 1, 12, 16) and t["mask"].shape == (2, 12, 16)
    image, mask = MaskItems(4)[1]
    assert torch.allclose(x[1], 2 * (image * 2 - 1))
    assert torch.equal(t["mask"][1], mask["mask"])


def test_prepare_item_refuses_a_mask_of_another_size():
    env = make_env()
    with pytest.raises(ValueError, match="does not match its image of size 12x16"):
        env.prepare_item(torch.rand(1, 12, 16), torch.zeros(12, 15, dtype=torch.long))
