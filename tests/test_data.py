"""Image preparation: resizing against PIL, and the interpolation option through the recipe and the pairs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image
from skimage import data as skdata

from domadapt.data.base import TensorImages
from domadapt.data.transforms import resize
from domadapt.data.unaligned import UnalignedPairs
from domadapt.errors import RecipeError
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data


@pytest.mark.parametrize("src, dst", [(96, 32), (8, 32), (28, 32)])
def test_bicubic_resize_matches_pil_bicubic(src, dst):
    photo = np.array(Image.fromarray(skdata.camera()).resize((src, src), Image.BICUBIC))
    pil = np.asarray(Image.fromarray(photo).resize((dst, dst), Image.BICUBIC), dtype=np.float32) / 255
    x = torch.from_numpy(photo).float()[None] / 255
    ours = resize(x, dst, "bicubic")[0].numpy()
    assert np.abs(ours - pil).max() <= 2 / 255  # PIL rounds to 8 bits
    assert ours.min() >= 0 and ours.max() <= 1
    assert np.abs(resize(x, dst, "bilinear")[0].numpy() - pil).max() > 5 / 255  # the check can tell them apart


def test_unknown_interpolation_is_refused():
    with pytest.raises(ValueError, match="'nearest'"):
        resize(torch.rand(1, 8, 8), 4, "nearest")
    data = tiny_recipe_data()
    data["data"] = {**data["data"], "interpolation": "nearest"}
    with pytest.raises(RecipeError, match=r"data\.interpolation.*'nearest'"):
        parse_recipe(data)


def test_pairs_resize_with_the_recipe_interpolation():
    images = TensorImages(torch.rand(4, 1, 10, 10), torch.zeros(4, dtype=torch.long))

    def first(interpolation):
        pairs = UnalignedPairs(images, images, 16, 16, False, 1, seed=0, interpolation=interpolation)
        return pairs[0][0]

    bilinear, bicubic = first("bilinear"), first("bicubic")
    assert bilinear.shape == bicubic.shape == (1, 16, 16)
    assert not torch.allclose(bilinear, bicubic)
    assert bicubic.min() >= -1 and bicubic.max() <= 1
