"""The disentanglement task: known answers through stand-in methods, and end to end through ``domadapt.api.fit``."""

import json

import numpy as np
import pytest
import torch

from domadapt.api import fit
from domadapt.errors import DataError, RecipeError
from domadapt.recipe import parse_recipe
from domadapt.tasks import TaskEnv
from domadapt_disentangle.data import ColoredMNISTDataset, LinearGaussianDataset
from domadapt_disentangle.task import DisentanglementTask


def _gauss(domain, **kw):
    return LinearGaussianDataset(LinearGaussianDataset.Config(domain=domain, train_size=kw.get("train", 1500),
                                                            test_size=kw.get("test", 800)))


class LatentOracle(torch.nn.Module):
    """Inverts the linear-Gaussian source exactly: place code = s, appearance code = a (or swapped)."""

    def __init__(self, source, swap=False):
        super().__init__()
        p = source.projection()
        offset, half = source.scale()
        self.p, self.offset, self.half = (torch.as_tensor(v, dtype=torch.float32) for v in (p, offset, half))
        self.pinv = torch.linalg.pinv(self.p)
        self.swap = swap

    def encode_codes(self, x):
        z = (self.half * x.flatten(1) + self.offset) @ self.pinv.T
        s, a = z[:, :5, None, None], z[:, 5:, None, None]
        return (a, s) if self.swap else (s, a)

    def decode(self, place, appearance):
        s, a = (appearance, place) if self.swap else (place, appearance)
        z = torch.cat([s, a], 1).flatten(1)
        return ((z @ self.p.T - self.offset) / self.half).reshape(-1, 1, 8, 8)


class ColourOracle(torch.nn.Module):
    """Place code: the grey digit (max over channels); appearance code: each channel's maximum."""

    def encode_codes(self, x):
        u = (x + 1) / 2
        return u.amax(1, keepdim=True), u.amax((2, 3), keepdim=True)

    def decode(self, place, appearance):
        return 2 * place * appearance - 1


def _env(method, domains, run_dir=None, image_size=8, channels=1):
    first, second = list(domains.values())[:2]
    return TaskEnv(method=method, method_name="oracle", source=first, target=second, image_size=image_size,
                   channels=channels, device=torch.device("cpu"), domains=domains, run_dir=run_dir,
                   source_domain=list(domains)[0], target_domain=list(domains)[1], log=lambda *_: None)


def test_gaussian_known_answer(tmp_path):
    domains = {"d0": _gauss(0), "d1": _gauss(1), "d2": _gauss(2)}
    result = DisentanglementTask().run(_env(LatentOracle(domains["d0"]), domains, tmp_path))
    place, app = result.rows["place_code"], result.rows["appearance_code"]
    assert place["cc_place_latent"] > 99.99 and app["cc_appearance_latent"] > 99.99
    assert place["cc1_place_latent"] > 99.99
    assert place["cc_appearance_latent"] < 5 and app["cc_place_latent"] < 5
    d = result.details
    assert d["n_train"] == 4500 and d["n_test"] == 2400 and d["scored_split"] == "test split"
    assert d["reconstruction_mse"] < 1e-8
    assert max(d["cc_place_code_appearance_code"]) < 0.1
    # Three domains move two coordinates of a: two domain-varying directions, three invariant ones.
    assert d["appearance_split"]["domain_varying_dims"] == 2 and d["appearance_split"]["domain_invariant_dims"] == 3
    assert place["cc_varying_appearance"] < 5 and place["cc_invariant_appearance"] < 5
    assert app["cc_varying_appearance"] > 99.99 and app["cc_invariant_appearance"] > 99.99
    assert np.allclose(np.abs(np.diag(d["pearson"]["place_code/place_latent"])), 1.0, atol=1e-4)
    assert (tmp_path / "correlations.png").stat().st_size > 10000
    assert set(result.row_titles) == {"place_code", "appearance_code"}
    assert "Place code" in str([c for c in result.table().columns[0]._cells])
    json.dumps(result.to_dict())

    swapped = DisentanglementTask().run(_env(LatentOracle(domains["d0"], swap=True), domains))
    assert swapped.rows["place_code"]["cc_appearance_latent"] > 99.99
    assert swapped.rows["place_code"]["cc_place_latent"] < 5


def test_colored_known_answer_and_figures(tmp_path):
    domains = {c: ColoredMNISTDataset(ColoredMNISTDataset.Config(color=c, limit=300))
               for c in ("red", "green", "white")}
    task = DisentanglementTask(DisentanglementTask.Config(probe_train_per_domain=200, tsne_points=60,
                                                          translation_rows=4))
    result = task.run(_env(ColourOracle(), domains, tmp_path, image_size=28, channels=3))
    place, app = result.rows["place_code"], result.rows["appearance_code"]
    assert place["digit_acc"] > 70 and app["color_acc"] == 100.0
    assert place["color_acc"] < 40                       # three colours: chance is 33.3
    assert app["digit_acc"] < 40
    d = result.details
    assert d["n_train"] == 600 and d["n_test"] == 900
    assert d["chance"]["color_acc"]["uniform"] == pytest.approx(100 / 3)
    assert d["colors"] == ["green", "red", "white"]
    for name in ("tsne_place.png", "tsne_appearance.png", "translations.png"):
        assert (tmp_path / name).stat().st_size > 10000, name
    assert sorted(d["files"]) == ["translations.png", "tsne_appearance.png", "tsne_place.png"]


def test_validation_mode_never_reads_test(tmp_path):
    class NoTest(LinearGaussianDataset):
        def load(self, split):
            if split == "test":
                raise AssertionError("test split read")
            return super().load(split)

    domains = {f"d{k}": NoTest(LinearGaussianDataset.Config(domain=k, train_size=1000)) for k in range(2)}
    task = DisentanglementTask(DisentanglementTask.Config(evaluate_on="validation", validation_fraction=0.25))
    result = task.run(_env(LatentOracle(domains["d0"]), domains, tmp_path))
    assert result.details["n_train"] == 1500 and result.details["n_test"] == 500
    assert result.details["scored_split"] == "validation part of the train split"
    assert result.rows["place_code"]["cc_place_latent"] > 99.99


def test_bad_targets_and_methods():
    from domadapt.testing import SyntheticShapes

    shapes = {k: SyntheticShapes(SyntheticShapes.Config(domain=k)) for k in ("A", "B")}
    with pytest.raises(DataError, match="needs item targets holding the latents 'place' and 'appearance'.*"
                                        "'digit' and 'color'.*domain 'A'.*gives int"):
        DisentanglementTask().check_data(shapes["A"], shapes["B"])
    with pytest.raises(DataError, match="domain 'A'"):
        DisentanglementTask().run(_env(ColourOracle(), shapes, image_size=16))
    mixed = {"g": _gauss(0), "c": ColoredMNISTDataset(ColoredMNISTDataset.Config(limit=8))}
    with pytest.raises(DataError, match="one kind of target"):
        DisentanglementTask().check_data(mixed["g"], mixed["c"])
    # Every domain is checked, not only the source and target.
    with pytest.raises(DataError, match="domain 'extra'"):
        DisentanglementTask().check_data(mixed["g"], mixed["g"], domains={"a": mixed["g"], "extra": shapes["A"]})
    with pytest.raises(RecipeError, match="encode_codes"):
        DisentanglementTask().run(_env(torch.nn.Identity(), {"d0": _gauss(0), "d1": _gauss(1)}))


def _gauss_recipe(**task):
    # The task's conformance recipe (FDN's linear toy, four steps) on more points, at a faster learning rate.
    recipe = DisentanglementTask.conformance_recipe(None)
    recipe["name"] = "tiny_gauss"
    for domain in recipe["data"]["domains"].values():
        domain.update(train_size=256, test_size=128)
    recipe["train"].update(lr=1e-3, threads=1)
    recipe["task"] = {"name": "disentanglement", **task}
    return recipe


def test_fit_gaussian_end_to_end(tmp_path):
    out = tmp_path / "run"
    result = fit(parse_recipe(_gauss_recipe()), run_dir=out, show_progress=False, log=lambda *_: None)
    rows = result.task.rows
    assert set(rows) == {"place_code", "appearance_code"}
    for row in rows.values():
        assert set(row) == {"cc_place_latent", "cc_appearance_latent", "cc1_place_latent", "cc1_appearance_latent",
                            "cc_varying_appearance", "cc_invariant_appearance"}
        assert all(0.0 <= v <= 100.0 for v in row.values())
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["task"] == "disentanglement" and metrics["details"]["n_test"] == 256
    assert (out / "correlations.png").is_file()


def test_fit_colored_end_to_end(tmp_path):
    recipe = {
        "name": "tiny_colored", "seed": 0,
        "data": {"image_size": 28, "channels": 3, "flip": False, "domains": {
            c: {"name": "colored_mnist", "color": c, "limit": 48} for c in ("blue", "red", "yellow")}},
        "method": {"name": "fdn", "arch": "mnist"},
        "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.1},
                   "place_domain": {"weight": 0.1}},
        "train": {"epochs": 1, "decay_epochs": 0, "steps_per_epoch": 2, "batch_size": 8, "lr": 3e-4,
                  "device": "cpu", "threads": 1, "sample_every": 0, "checkpoint_every": 1000},
        "task": {"name": "disentanglement", "tsne_points": 30, "probe_max_iter": 50, "translation_rows": 3},
    }
    out = tmp_path / "run"
    result = fit(parse_recipe(recipe), run_dir=out, show_progress=False, log=lambda *_: None)
    rows = result.task.rows
    assert set(rows) == {"place_code", "appearance_code"}
    assert all(set(r) == {"digit_acc", "color_acc"} for r in rows.values())
    assert result.task.details["place_code_dim"] == 1024 and result.task.details["appearance_code_dim"] == 8
    for name in ("tsne_place.png", "tsne_appearance.png", "translations.png", "metrics.json"):
        assert (out / name).is_file(), name


def test_fit_refuses_bad_targets_before_training(tmp_path):
    recipe = _gauss_recipe()
    recipe["data"]["image_size"] = 16
    recipe["data"]["domains"] = {"A": {"name": "synthetic_shapes", "domain": "A"},
                                 "B": {"name": "synthetic_shapes", "domain": "B"}}
    out = tmp_path / "run"
    with pytest.raises(DataError, match="disentanglement task needs item targets"):
        fit(parse_recipe(recipe), run_dir=out, show_progress=False)
    assert not out.exists()


def test_fit_checks_every_domain_before_training(tmp_path):
    recipe = _gauss_recipe()
    recipe["data"]["domains"]["d2"] = {"name": "synthetic_shapes", "size": 8}
    out = tmp_path / "run"
    with pytest.raises(DataError, match="domain 'd2'"):
        fit(parse_recipe(recipe), run_dir=out, show_progress=False)
    assert not out.exists()
