"""The registered augmentation transforms: contract, determinism, draw order and geometry."""

from __future__ import annotations

import pytest
import torch

from domadapt.config import build
from domadapt.data.augmentations import (ColorJitter, Flip, FourCornerPerspective, RandomCrop, Transform,
                                         apply_all)
from domadapt.errors import RecipeError

SIZE = (6, 7)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def image(c: int = 3, h: int = 9, w: int = 10, seed: int = 0) -> torch.Tensor:
    return torch.rand((c, h, w), generator=gen(1000 + seed))


def coordinate_image(h: int, w: int) -> torch.Tensor:
    """Channel 0 holds x / w and channel 1 y / h of each pixel's centre; channel 2 is constant."""
    xs = ((torch.arange(w, dtype=torch.float32) + 0.5) / w).expand(h, w)
    ys = ((torch.arange(h, dtype=torch.float32) + 0.5) / h).unsqueeze(1).expand(h, w)
    return torch.stack([xs, ys, torch.full((h, w), 0.5)])


RANDOM = [Flip(), RandomCrop(), ColorJitter(), FourCornerPerspective(),
          FourCornerPerspective(FourCornerPerspective.Config(p=0.5))]


def test_default_construction_and_config_bounds():
    assert Flip().config.p == 0.5
    assert RandomCrop().config is None
    assert (ColorJitter().config.brightness, ColorJitter().config.contrast, ColorJitter().config.saturation,
            ColorJitter().config.hue) == (0.2, 0.2, 0.2, 0.0)
    assert (FourCornerPerspective().config.scale, FourCornerPerspective().config.p) == (0.25, 1.0)
    assert isinstance(Flip(), Transform)
    with pytest.raises(RecipeError):
        build(ColorJitter.Config, {"hue": 0.6})
    with pytest.raises(RecipeError):
        build(ColorJitter.Config, {"brightness": -0.1})
    with pytest.raises(RecipeError):
        build(Flip.Config, {"p": 1.5})
    with pytest.raises(RecipeError):
        build(FourCornerPerspective.Config, {"scale": 0.7})


@pytest.mark.parametrize("t", RANDOM, ids=lambda t: repr(t))
def test_same_seed_same_output_different_seeds_differ(t):
    x = image()
    assert torch.equal(t(x, gen(3), SIZE), t(x, gen(3), SIZE))
    outputs = [t(x, gen(s), SIZE) for s in range(12)]
    assert any(o.shape != outputs[0].shape or not torch.equal(o, outputs[0]) for o in outputs[1:])


@pytest.mark.parametrize("t", RANDOM + [RandomCrop()], ids=lambda t: repr(t))
@pytest.mark.parametrize("c", [1, 3])
def test_range_dtype_and_channels_kept(t, c):
    x = image(c)
    for s in range(5):
        y = t(x, gen(s), SIZE)
        assert y.dtype == torch.float32 and y.ndim == 3 and y.shape[0] == c
        assert y.min() >= 0.0 and y.max() <= 1.0


def test_global_rng_untouched():
    state = torch.random.get_rng_state()
    x = image()
    for s in range(3):
        apply_all(RANDOM, x, gen(s), SIZE)
        apply_all(RANDOM, image(1), gen(s), SIZE)
    assert torch.equal(torch.random.get_rng_state(), state)


def test_flip_follows_its_single_draw():
    x = image()
    for s in range(20):
        u = float(torch.rand((), generator=gen(s)))
        g = gen(s)
        y = Flip(Flip.Config(p=0.5))(x, g, SIZE)
        assert torch.equal(y, x.flip(-1) if u < 0.5 else x)
        # exactly one draw was taken
        ref = gen(s)
        torch.rand((), generator=ref)
        assert torch.equal(g.get_state(), ref.get_state())
    assert all(torch.equal(Flip(Flip.Config(p=0.0))(x, gen(s), SIZE), x) for s in range(20))
    assert all(torch.equal(Flip(Flip.Config(p=1.0))(x, gen(s), SIZE), x.flip(-1)) for s in range(20))


def test_crop_is_the_slice_at_the_drawn_offsets():
    x = image(h=9, w=10)
    h, w = SIZE
    tops_lefts = set()
    for s in range(10):
        ref = gen(s)
        top = int(torch.randint(0, 9 - h + 1, (), generator=ref))
        left = int(torch.randint(0, 10 - w + 1, (), generator=ref))
        tops_lefts.add((top, left))
        y = RandomCrop()(x, gen(s), SIZE)
        assert y.shape == (3, h, w)
        assert torch.equal(y, x[:, top:top + h, left:left + w])
    assert len(tops_lefts) > 1
    same = image(h=6, w=7)
    assert torch.equal(RandomCrop()(same, gen(0), SIZE), same)


def test_crop_too_small_names_both_sizes():
    with pytest.raises(ValueError, match=r"6x7.*5x10"):
        RandomCrop()(image(h=5, w=10), gen(0), SIZE)
    with pytest.raises(ValueError, match=r"6x7.*9x6"):
        RandomCrop()(image(h=9, w=6), gen(0), SIZE)


def test_color_jitter_default_changes_colour_and_zero_options_are_identity():
    x = image(3, 8, 8)
    y = ColorJitter()(x, gen(0), SIZE)
    assert y.shape == x.shape and not torch.allclose(y, x, atol=1e-3)
    assert y.min() >= 0.0 and y.max() <= 1.0
    off = ColorJitter(ColorJitter.Config(brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0))
    for c in (1, 3):
        xc = image(c, 8, 8)
        assert torch.allclose(off(xc, gen(1), SIZE), xc, atol=1e-6)


def test_color_jitter_grey_images_and_draw_count():
    grey = image(1, 8, 8)
    strong = ColorJitter(ColorJitter.Config(brightness=0.5, contrast=0.5, saturation=0.5, hue=0.2))
    y = strong(grey, gen(2), SIZE)
    assert y.shape == grey.shape and not torch.allclose(y, grey, atol=1e-3)
    g1, g3 = gen(5), gen(5)
    strong(grey, g1, SIZE)
    strong(image(3, 8, 8), g3, SIZE)
    assert torch.equal(g1.get_state(), g3.get_state())
    # four draws, whatever the options
    ref = gen(5)
    torch.rand((4,), generator=ref)
    g0 = gen(5)
    ColorJitter(ColorJitter.Config(0.0, 0.0, 0.0, 0.0))(grey, g0, SIZE)
    assert torch.equal(g0.get_state(), ref.get_state())
    assert torch.equal(g1.get_state(), ref.get_state())


def test_color_jitter_hue_changes_only_hue():
    x = image(3, 8, 8)
    y = ColorJitter(ColorJitter.Config(brightness=0.0, contrast=0.0, saturation=0.0, hue=0.3))(x, gen(4), SIZE)
    assert not torch.allclose(y, x, atol=1e-3)
    # a hue shift keeps each pixel's max (HSV value)
    assert torch.allclose(y.amax(0), x.amax(0), atol=1e-5)


def _drawn_points(seed: int, scale: float, h: int, w: int):
    ref = gen(seed)
    u = [float(torch.rand((), generator=ref)) for _ in range(8)]
    lo_x, hi_x = (0.0, scale * w), ((1 - scale) * w, w)
    lo_y, hi_y = (0.0, scale * h), ((1 - scale) * h, h)
    boxes = [(lo_x, lo_y), (lo_x, hi_y), (hi_x, lo_y), (hi_x, hi_y)]  # tl, bl, tr, br
    return [(bx[0] + (bx[1] - bx[0]) * u[2 * i], by[0] + (by[1] - by[0]) * u[2 * i + 1])
            for i, (bx, by) in enumerate(boxes)]


@pytest.mark.parametrize("seed", range(8))
def test_perspective_output_corners_show_the_drawn_points(seed):
    h, w = 24, 32
    x = coordinate_image(h, w)
    y = FourCornerPerspective()(x, gen(seed), SIZE)
    assert y.shape == x.shape
    xs, ys = y[0] * w, y[1] * h  # the input coordinates each output pixel shows
    points = _drawn_points(seed, 0.25, h, w)
    # (row, column) of each output corner pixel and the step towards the image's inside; tl, bl, tr, br
    corners = [(0, 0, 1, 1), (h - 1, 0, -1, 1), (0, w - 1, 1, -1), (h - 1, w - 1, -1, -1)]
    for (r, c, dr, dc), (px, py) in zip(corners, points):
        for field, expected, side in ((xs, px, w), (ys, py, h)):
            # The corner pixel's centre lies half a pixel inside the image corner: extrapolate from it and its
            # neighbours to the corner itself. The coordinate image is flat beyond its outer pixel centres, so
            # both values are compared within [0.5, side - 0.5].
            v = float(field[r, c])
            at_corner = v - 0.5 * (float(field[r, c + dc]) - v) - 0.5 * (float(field[r + dr, c]) - v)
            clip = lambda u: min(max(u, 0.5), side - 0.5)  # noqa: E731
            assert abs(clip(at_corner) - clip(expected)) <= 0.25, (r, c, at_corner, expected)
            # and the corner pixel itself shows the drawn point within a pixel of the output
            assert abs(v - clip(expected)) <= 0.5 * (abs(float(field[r, c + dc]) - v)
                                                    + abs(float(field[r + dr, c]) - v)) + 0.25
    # the constant channel stays constant: no black creeps in from outside the image
    assert torch.allclose(y[2], torch.full((h, w), 0.5), atol=1e-5)


def test_perspective_corner_check_tells_the_roles_apart():
    # The corner test above is not passed by the opposite reading of torchvision's arguments (drawn points as
    # where the image corners go): then the output's top-left pixel is far from the drawn top-left point.
    from torchvision.transforms.v2 import functional as TF
    h, w = 24, 32
    x = coordinate_image(h, w)
    tl, bl, tr, br = _drawn_points(0, 0.25, h, w)
    swapped = TF.perspective(x, [[0, 0], [w, 0], [w, h], [0, h]], [list(tl), list(tr), list(br), list(bl)])
    ours = FourCornerPerspective()(x, gen(0), SIZE)
    assert abs(float(ours[0, 0, 0]) * w - tl[0]) < 1.0
    assert abs(float(swapped[0, 0, 0]) * w - tl[0]) > 2.0


def test_perspective_is_a_real_warp_and_draw_order():
    h, w = 24, 32
    x = coordinate_image(h, w)
    g = gen(1)
    y = FourCornerPerspective(FourCornerPerspective.Config(scale=0.4))(x, g, SIZE)
    ref = gen(1)
    torch.rand((8,), generator=ref)
    assert torch.equal(g.get_state(), ref.get_state())  # eight draws when p = 1
    assert not torch.allclose(y, x, atol=0.05)
    # inside the warp, x still grows along a row and y down a column (no flip, no rotation by 90 degrees)
    assert (y[0, h // 2, 1:] > y[0, h // 2, :-1]).all()
    assert (y[1, 1:, w // 2] > y[1, :-1, w // 2]).all()


def test_perspective_scale_zero_is_identity():
    x = image(3, 12, 16)
    y = FourCornerPerspective(FourCornerPerspective.Config(scale=0.0))(x, gen(0), SIZE)
    assert y.shape == x.shape
    assert torch.allclose(y, x, atol=1e-4)
    grey = image(1, 12, 16)
    assert torch.allclose(FourCornerPerspective(FourCornerPerspective.Config(scale=0.0))(grey, gen(0), SIZE),
                          grey, atol=1e-4)


def test_perspective_probability():
    x = image()
    never = FourCornerPerspective(FourCornerPerspective.Config(p=0.0))
    g = gen(0)
    assert torch.equal(never(x, g, SIZE), x)
    ref = gen(0)
    torch.rand((), generator=ref)
    assert torch.equal(g.get_state(), ref.get_state())  # only the one apply draw
    half = FourCornerPerspective(FourCornerPerspective.Config(p=0.5))
    applied = [not torch.equal(half(x, gen(s), SIZE), x) for s in range(20)]
    expected = [float(torch.rand((), generator=gen(s))) < 0.5 for s in range(20)]
    assert applied == expected


def test_apply_all_applies_in_order():
    x = image(3, 9, 10)
    ts = [RandomCrop(), Flip(Flip.Config(p=1.0)), ColorJitter()]
    g, ref = gen(7), gen(7)
    y = apply_all(ts, x, g, SIZE)
    expected = x
    for t in ts:
        expected = t(expected, ref, SIZE)
    assert torch.equal(y, expected) and y.shape == (3, *SIZE)
    assert torch.equal(apply_all([], x, gen(0), SIZE), x)


def test_rejects_non_images():
    with pytest.raises(ValueError, match="C, H, W"):
        Flip()(torch.rand(2, 3, 4, 4), gen(0), SIZE)
    with pytest.raises(ValueError, match="C = 1 or 3"):
        ColorJitter()(torch.rand(2, 4, 4), gen(0), SIZE)
