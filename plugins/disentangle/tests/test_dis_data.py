"""The two datasets: shapes, ranges, determinism, the shared projection, the domain means and the targets."""

import numpy as np
import pytest
import torch

from domadapt.errors import RecipeError
from domadapt.recipe import parse_recipe
from domadapt.tasks import TaskEnv
from domadapt_disentangle.data import (COLOR_NAMES, COLORS, ColoredMNISTDataset, LinearGaussianDataset,
                                       appearance_mean, mnist_split)


def _gauss(**kw):
    kw.setdefault("train_size", 600)
    kw.setdefault("test_size", 300)
    return LinearGaussianDataset(LinearGaussianDataset.Config(**kw))


def test_linear_gaussian_items():
    ds = _gauss(domain=1).load("train")
    assert len(ds) == 600
    image, target = ds[3]
    assert image.shape == (1, 8, 8) and image.dtype == torch.float32
    assert set(target) == {"place", "appearance", "domain"}
    assert len(target["place"]) == 5 and len(target["appearance"]) == 5
    assert all(isinstance(v, float) for v in target["place"] + target["appearance"])
    assert target["domain"] == 1 and isinstance(target["domain"], int)
    assert ds.target(3) == target
    assert len(_gauss().load("test")) == 300


def test_linear_gaussian_range_and_determinism():
    a, b = _gauss(domain=0, train_size=10000), _gauss(domain=0, train_size=10000)
    x = a.load("train").images
    assert torch.equal(x, b.load("train").images)
    assert not torch.equal(a.load("test").images[:300], x[:300])  # splits are drawn from different seeds
    for k in range(6):
        u = _gauss(domain=k, train_size=10000).load("train").images
        assert float(((u < 0) | (u > 1)).float().mean()) < 1e-3
    assert not torch.equal(_gauss(seed=1).load("train").images, _gauss(seed=0).load("train").images)


def test_linear_gaussian_is_x_equals_p_times_latents():
    src = _gauss(domain=1)
    ds = src.load("train")
    s = np.array([t["place"] for t in map(ds.target, range(len(ds)))])
    a = np.array([t["appearance"] for t in map(ds.target, range(len(ds)))])
    # Domain 0's map takes domain 1's latents to domain 1's images: one projection and one scaling for all.
    zero = _gauss(domain=0)
    np.testing.assert_array_equal(zero.projection(), src.projection())
    assert zero.scale()[1] == src.scale()[1]
    torch.testing.assert_close(zero.to_image(s, a), ds.images)
    # The images are an affine function of [s; a] of rank 10: the latents are linearly recoverable.
    flat = ds.images.reshape(len(ds), -1).double().numpy()
    z = np.c_[s, a, np.ones(len(ds))]
    coef, *_ = np.linalg.lstsq(z, flat, rcond=None)
    assert np.abs(z @ coef - flat).max() < 1e-5
    assert np.linalg.matrix_rank(coef[:10], tol=1e-6) == 10
    assert not np.array_equal(_gauss(process_seed=1).projection(), src.projection())


def test_appearance_means_differ_by_domain_and_place_does_not():
    stats = {}
    for k in range(3):
        ds = _gauss(domain=k, train_size=4000).load("train")
        s = np.array([ds.target(i)["place"] for i in range(len(ds))])
        a = np.array([ds.target(i)["appearance"] for i in range(len(ds))])
        stats[k] = s.mean(0), a.mean(0), a.std(0)
    base = np.array([-0.4, -0.2, 0.0, 0.2, 0.4])
    for k, (ms, ma, sa) in stats.items():
        np.testing.assert_allclose(ms, [-0.3, -0.1, 0.1, 0.3, 0.5], atol=0.01)
        np.testing.assert_allclose(ma, appearance_mean(list(base), k, 0.4), atol=0.01)
        np.testing.assert_allclose(sa, 0.1, atol=0.01)
    np.testing.assert_allclose(stats[1][1] - stats[0][1], [0.4, 0, 0, 0, 0], atol=0.01)
    np.testing.assert_allclose(stats[2][1] - stats[0][1], [0, 0.4, 0, 0, 0], atol=0.01)
    # Domains 0..5 move every coordinate: their mean differences span the appearance space.
    diffs = np.array([appearance_mean(list(base), k, 0.4) - base for k in range(1, 6)])
    assert np.linalg.matrix_rank(diffs) == 5
    np.testing.assert_allclose(appearance_mean(list(base), 6, 0.4) - base, [0.8, 0, 0, 0, 0])


def test_targets_collate_into_tensors():
    src = _gauss(domain=1)
    env = TaskEnv(method=None, method_name="x", source=src, target=src, image_size=8, channels=1,
                  device=torch.device("cpu"), batch_size=128)
    x, t = next(iter(env.batches(src.load("test"), with_targets=True)))
    assert x.shape == (128, 1, 8, 8) and float(x.min()) >= -1.0 - 1e-6
    assert t["place"].shape == (128, 5) and t["place"].dtype == torch.float64
    assert t["appearance"].shape == (128, 5)
    assert t["domain"].dtype == torch.long and bool((t["domain"] == 1).all())


def test_colored_mnist_images_and_targets():
    red = ColoredMNISTDataset(ColoredMNISTDataset.Config(color="red"))
    train, test = red.load("train"), red.load("test")
    assert len(train) == 4000 and len(test) == 1000
    image, target = test[0]
    assert image.shape == (3, 28, 28) and image.dtype == torch.float32
    assert float(image.min()) >= 0.0 and float(image.max()) <= 1.0 and float(image.max()) > 0.5
    assert float(image[1:].abs().max()) == 0.0  # red: green and blue channels are empty
    assert target == {"digit": target["digit"], "color": COLOR_NAMES.index("red")}
    assert 0 <= target["digit"] <= 9
    white = ColoredMNISTDataset(ColoredMNISTDataset.Config(color="white")).load("test")
    torch.testing.assert_close(white.images[:, 0], white.images[:, 2])
    torch.testing.assert_close(white.images[:, 0], test.images[:, 0])  # the same digits in every colour
    cyan = ColoredMNISTDataset(ColoredMNISTDataset.Config(color="cyan")).load("test")
    assert cyan.target(0)["color"] == 2 and float(cyan.images[:, 0].abs().max()) == 0.0
    assert [t for t in COLORS.values()][COLOR_NAMES.index("magenta")] == (1.0, 0.0, 1.0)


def test_colored_mnist_split_is_fixed_and_disjoint():
    tr, te = mnist_split()
    assert len(tr) == 4000 and len(te) == 1000 and not set(tr) & set(te)
    tr2, te2 = mnist_split()
    assert np.array_equal(tr, tr2) and np.array_equal(te, te2)
    ds = ColoredMNISTDataset(ColoredMNISTDataset.Config(color="blue")).load("train")
    digits = np.array([ds.target(i)["digit"] for i in range(len(ds))])
    assert set(digits.tolist()) == set(range(10)) and len(set(digits[:50].tolist())) > 5  # shuffled, not sorted
    small = ColoredMNISTDataset(ColoredMNISTDataset.Config(color="blue", limit=16)).load("train")
    assert len(small) == 16 and torch.equal(small.images, ds.images[:16])


def test_recipe_options_are_checked():
    base = {"data": {"image_size": 28, "flip": False, "domains": {
        "a": {"name": "colored_mnist", "color": "red"}, "b": {"name": "colored_mnist", "color": "purple"}}},
        "method": {"name": "fdn", "arch": "mnist"}}
    with pytest.raises(RecipeError, match="data.domains.b.color"):
        parse_recipe(base)
    gauss = {"data": {"image_size": 8, "channels": 1, "flip": False, "domains": {
        "a": {"name": "linear_gaussian"}, "b": {"name": "linear_gaussian", "domain": -1}}},
        "method": {"name": "fdn", "arch": "linear", "place_channels": 5, "appearance_dim": 5}}
    with pytest.raises(RecipeError, match="data.domains.b.domain"):
        parse_recipe(gauss)
