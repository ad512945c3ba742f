"""FDN's place recognition protocol through the place task: frame-numbered passes (Partitioned Nordland,
Alderley), the ``feature`` descriptor on FDN's place code against the reference code's own computation, the
task's ``pairs`` of a many-domain recipe, ``pr_rule``, and the synthetic route's appearance conditions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from domadapt.config import build
from domadapt.errors import DataError, RecipeError
from domadapt.methods.fdn import FDNMethod
from domadapt.recipe import parse_recipe
from domadapt.tasks import TaskEnv
from domadapt_place import synthetic
from domadapt_place.data import VPRFolderDataset, parse_frame_name
from domadapt_place.metrics import pr_auc
from domadapt_place.synthetic import CONDITIONS, SyntheticRouteDataset
from domadapt_place.task import PlaceRecognitionTask

SEASONS = ("spring", "winter")
FRAMES = 30


def nordland(root: Path, seasons=SEASONS, frames=FRAMES, size=24, names="{:05d}.png", seed=0) -> Path:
    """A Partitioned-Nordland-shaped tree: ``Dataset_images/{train,test}/{season}_images_{split}/`` with
    frame-numbered images; frame ``i`` shows the same random texture in every season, with the season's colour
    cast and its own noise."""
    rng = np.random.default_rng(seed)
    for split in ("train", "test"):
        places = rng.random((frames, size, size, 3))
        for k, season in enumerate(seasons):
            folder = root / "Dataset_images" / split / f"{season}_images_{split}"
            folder.mkdir(parents=True)
            cast = np.array([1.0, 1.0 - 0.3 * k, 1.0 - 0.5 * k])
            for i in range(frames):
                img = 0.5 * places[i] * cast + 0.5 * rng.random((size, size, 3))
                Image.fromarray((255 * img).astype(np.uint8)).save(folder / names.format(i + 1))
    return root / "Dataset_images"


def frame_source(root: Path, season: str) -> dict:
    return {"name": "vpr_folder", "layout": "frames", "root": str(root), "pass_name": f"{season}_images_{{split}}"}


# ------------------------------------------------------------------------------------------------ frame passes


def test_frame_numbers_from_file_names():
    assert parse_frame_name("00042.png") == 42
    assert parse_frame_name("Image00042.jpg") == 42
    assert parse_frame_name("7.png") == 7
    assert parse_frame_name("frame_3_left_0012.png") == 12
    assert parse_frame_name("cover.png") is None


def test_frame_layout_reads_a_nordland_tree(tmp_path):
    # Unpadded names sort as 1, 10, 11, ..., 2: the pass is put in frame order, not name order.
    root = nordland(tmp_path, frames=12, names="{}.png")
    src = VPRFolderDataset(build(VPRFolderDataset.Config, {k: v for k, v in frame_source(root, "winter").items()
                                                         if k != "name"}))
    assert src.short_name == "winter_images"
    ds = src.load("test")
    assert ds.folder == root / "test" / "winter_images_test"
    assert ds.frames.tolist() == list(range(1, 13))
    assert ds.names[:3] == ["1.png", "2.png", "3.png"]
    np.testing.assert_array_equal(ds.positions, np.stack([np.arange(1, 13), np.zeros(12)], 1))
    assert ds.target(9) == {"position": [10.0, 0.0], "frame": 10, "name": "10.png"}
    assert len(src.load("train")) == 12
    spaced = VPRFolderDataset(build(VPRFolderDataset.Config, {**{k: v for k, v in frame_source(
        root, "winter").items() if k != "name"}, "frame_spacing": 2.5, "label": "winter"}))
    assert spaced.short_name == "winter"
    assert spaced.load("test").target(1)["position"] == [5.0, 0.0]


def test_frame_layout_errors_are_one_line(tmp_path):
    cfg = {k: v for k, v in frame_source(tmp_path / "nowhere", "spring").items() if k != "name"}
    with pytest.raises(DataError) as exc:
        VPRFolderDataset(build(VPRFolderDataset.Config, cfg)).load("test")
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(tmp_path / "nowhere" / "test" / "spring_images_test") in msg and "docs/place_data.md" in msg
    folder = tmp_path / "d" / "test" / "p"
    folder.mkdir(parents=True)
    for name in ("0001.png", "01.png"):
        Image.new("RGB", (8, 8)).save(folder / name)
    cfg = {"layout": "frames", "root": str(tmp_path / "d"), "pass_name": "p"}
    with pytest.raises(DataError, match="both hold frame 1"):
        VPRFolderDataset(build(VPRFolderDataset.Config, cfg)).load("test")
    (folder / "01.png").rename(folder / "cover.png")
    with pytest.raises(DataError, match="no frame number in the file name 'cover.png'"):
        VPRFolderDataset(build(VPRFolderDataset.Config, cfg)).load("test")


def test_vpr_layout_keeps_its_pass_names():
    with pytest.raises(RecipeError, match="expected 'database' or 'queries'"):
        build(VPRFolderDataset.Config, {"pass_name": "spring_images_{split}"})
    with pytest.raises(RecipeError, match="frame_spacing is for layout: frames"):
        build(VPRFolderDataset.Config, {"frame_spacing": 2.0})
    # An existing recipe's source resolves to what it did before (the new options are null).
    cfg = build(VPRFolderDataset.Config, {"pass_name": "queries"})
    assert (cfg.layout, cfg.frame_spacing, cfg.label) == (None, None, None)


def test_missing_nordland_stops_fit_with_one_line(tmp_path):
    from domadapt.api import fit

    data = fdn_recipe(tmp_path / "absent" / "Dataset_images", ["spring", "winter"], image_size=128)
    run_dir = tmp_path / "run"
    with pytest.raises(DataError) as exc:
        fit(parse_recipe(data), run_dir, show_progress=False, log=lambda _: None)
    assert "\n" not in str(exc.value) and "spring_images_test" in str(exc.value)
    assert not run_dir.exists()  # stopped before training and before the run directory was made


# ------------------------------------------------------------------ FDN's place code against the reference code


def fdn_recipe(root: Path, seasons, image_size=128, task: dict | None = None, method: dict | None = None) -> dict:
    return {
        "name": "fdn_place", "seed": 0,
        "data": {"domains": {s: frame_source(root, s) for s in seasons}, "source": seasons[0],
                 "target": seasons[1], "image_size": image_size, "flip": False},
        "method": method or {"name": "fdn", "base": 4},
        "losses": {"reconstruction": {}, "appearance_compat": {"weight": 0.003}, "place_domain": {"weight": 0.01}},
        "train": {"device": "cpu", "epochs": 1, "decay_epochs": 0, "batch_size": 4},
        "task": {"name": "place_recognition", "descriptor": {"name": "feature"}, "protocols": ["adapted"],
                 "directions": ["ab"], "frames_aligned": True, "frame_ks": [0, 1, 3, 5], "pr_frames": 3,
                 "distances": [1.0, 3.0, 10.0], "grid_queries": 0, **(task or {})},
    }


def reference_fdn_evaluation(db_codes: np.ndarray, query_codes: np.ndarray, place_threshold: int = 3):
    """FDN's evaluation written out from its description (dawnos/fdn-pr, ``FDNTrainer._evaluate_epoch_impl``
    and ``compute_pr``): codes flattened and L2-normalised, cosine scores, per query the best database image
    and its score, correct within ``place_threshold`` frames, scikit-learn's PR curve of the correctness flags
    ranked by score, ``smooth_pr``'s 11 levels, ``auc``. Returns (area, accuracy)."""
    metrics = pytest.importorskip("sklearn.metrics")
    d = db_codes.reshape(len(db_codes), -1).astype(np.float64)
    q = query_codes.reshape(len(query_codes), -1).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    scores = d @ q.T
    best, pick = scores.max(axis=0), scores.argmax(axis=0)
    correct = np.abs(pick - np.arange(len(q))) <= place_threshold
    precision, recall, _ = metrics.precision_recall_curve(correct, best)
    # The scikit-learn release the reference code ran (0.21) ended the curve where full recall is first reached.
    j = int(np.flatnonzero(recall == recall.max()).max())
    precision, recall = precision[j:], recall[j:]
    levels = np.linspace(0.0, 1.0, 11)
    smooth = np.array([precision[:int(np.argmin(np.abs(r - recall))) + 1].max() for r in levels])
    return float(metrics.auc(levels, smooth)), float(correct.mean()), correct


@pytest.fixture(scope="module")
def fdn_env(tmp_path_factory):
    root = nordland(tmp_path_factory.mktemp("nordland"))
    recipe = parse_recipe(fdn_recipe(root, list(SEASONS)))
    torch.manual_seed(0)
    method = recipe.method.cls(recipe.method.config, channels=3, image_size=128).eval()
    domains = {s.domain: s.cls(s.config) for s in recipe.domains}
    env = TaskEnv(method=method, method_name="fdn", source=domains["spring"], target=domains["winter"],
                  image_size=128, channels=3, device=torch.device("cpu"), domains=domains,
                  source_domain="spring", target_domain="winter", batch_size=8, log=lambda _: None)
    return recipe, env


def encode_pass(env: TaskEnv, source) -> np.ndarray:
    ds = source.load("test")
    return torch.cat(list(env.encoded(ds, "A", 128, 8))).numpy()


def test_fdn_place_code_is_the_feature_descriptor(fdn_env):
    recipe, env = fdn_env
    assert isinstance(env.method, FDNMethod) and env.method.encoded_channels() == 64
    codes = encode_pass(env, env.source)
    assert codes.shape == (FRAMES, 64, 8, 8)
    task = recipe.task.cls(recipe.task.config)
    result = task.run(env)
    assert list(result.rows) == ["adapted_ab"]
    assert result.details["adapted_ab"]["descriptor_dim"] == 64 * 8 * 8


def test_pr_auc_and_accuracy_equal_the_reference_computation(fdn_env):
    recipe, env = fdn_env
    area, accuracy, correct = reference_fdn_evaluation(encode_pass(env, env.source), encode_pass(env, env.target))
    assert 0 < correct.sum() < len(correct)  # a curve with true and false matches
    row = recipe.task.cls(recipe.task.config).run(env).rows["adapted_ab"]
    assert row["pr_auc"] == pytest.approx(100.0 * area, abs=1e-9)
    assert row["frames±3"] == pytest.approx(100.0 * accuracy, abs=1e-9)


def test_pr_rule_trapezoid_integrates_the_raw_curve(fdn_env):
    recipe, env = fdn_env
    options = {k: v for k, v in recipe.task.to_dict().items() if k != "name"}
    row = PlaceRecognitionTask(build(PlaceRecognitionTask.Config, {**options, "pr_rule": "trapezoid"})).run(
        env).rows["adapted_ab"]
    d = encode_pass(env, env.source).reshape(FRAMES, -1)
    q = encode_pass(env, env.target).reshape(FRAMES, -1)
    scores = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    correct = np.abs(scores.argmax(axis=0) - np.arange(FRAMES)) <= 3
    assert row["pr_auc"] == pytest.approx(100.0 * pr_auc(scores.max(axis=0), correct, rule="trapezoid"),
                                          abs=1e-6)


def test_fdn11_keeps_the_reference_curve_cut_at_full_recall():
    # Thresholds below the one that first reaches full recall add only wrong matches: scikit-learn 0.21 (the
    # reference code's) dropped them, current releases keep them at the start of the curve. The levels whose
    # nearest curve point has full recall (0.8, 0.9, 1.0 here) then take the precision 2/5 of accepting every
    # match instead of 2/3, and the area drops by 0.1 * (4/15) * (1/2 + 1 + 1).
    metrics = pytest.importorskip("sklearn.metrics")
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5])
    correct = np.array([True, False, True, False, False])
    levels = np.linspace(0.0, 1.0, 11)
    precision, recall, _ = metrics.precision_recall_curve(correct, scores)  # current scikit-learn: no cut
    uncut = np.array([precision[:int(np.argmin(np.abs(r - recall))) + 1].max() for r in levels])
    assert uncut[-1] == pytest.approx(2 / 5)
    assert uncut[-4:].tolist() == pytest.approx([2 / 3, 2 / 5, 2 / 5, 2 / 5])
    assert pr_auc(scores, correct) - float(metrics.auc(levels, uncut)) == pytest.approx(0.1 * (4 / 15) * 2.5)


# ------------------------------------------------------------------------------------------------ task.pairs


TINY_ROUTE = {"name": "synthetic_route", "route_length": 60.0, "ref_spacing": 3.0, "query_spacing": 2.5,
              "image_size": [32, 48], "pass_name": "database"}


@pytest.fixture(scope="module")
def route_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("route") / "r"


def conditions_recipe(root: Path, names, task: dict) -> dict:
    return {"name": "conditions", "seed": 0,
            "data": {"domains": {c: {**TINY_ROUTE, "root": str(root), "condition": c} for c in names},
                     "image_size": [32, 48]},
            "method": {"name": "passthrough"}, "losses": {},
            "train": {"device": "cpu", "epochs": 1, "decay_epochs": 0},
            "task": {"name": "place_recognition", "descriptor": {"name": "feature"}, "protocols": ["raw"],
                     "frames_aligned": True, "frame_ks": [0, 1, 3], "pr_frames": 1, "grid_queries": 0, **task}}


def test_pairs_evaluate_named_domains_of_one_run(route_root, tmp_path):
    from domadapt.api import fit

    names = ["day", "dusk", "night"]
    pairs = [["day", "night"], ["night", "dusk"], ["dusk", "day"]]
    many = fit(parse_recipe(conditions_recipe(route_root, names, {"pairs": pairs})), tmp_path / "many",
               show_progress=False, log=lambda _: None).task
    assert list(many.rows) == ["raw_day_night", "raw_night_dusk", "raw_dusk_day"]
    assert many.row_titles["raw_night_dusk"] == "raw, night→dusk"
    assert many.details["raw_night_dusk"]["reference"] == {"source": "route night", "domain": "night",
                                                           "images": 20}
    assert many.title.endswith("day: route day, night: route night, dusk: route dusk")
    # The same rows as a two-domain run of that pair in direction ab.
    data = conditions_recipe(route_root, ["night", "dusk"], {"directions": ["ab"]})
    two = fit(parse_recipe(data), tmp_path / "two", show_progress=False, log=lambda _: None).task
    assert two.rows["raw_ab"] == many.rows["raw_night_dusk"]
    for row in many.rows.values():
        assert {"frames±0", "frames±1", "frames±3", "pr_auc"} <= set(row)


def test_pairs_checks(route_root, tmp_path):
    from domadapt.api import fit

    for bad, match in (([["day", "day"]], "two different domain names"), ([], "pairs is empty"),
                       ([["day", "dusk"], ["day", "dusk"]], "names a pair twice"), ([["day"]], "expected")):
        with pytest.raises(RecipeError, match=match):
            parse_recipe(conditions_recipe(route_root, ["day", "dusk"], {"pairs": bad}))
    data = conditions_recipe(route_root, ["day", "dusk"], {"pairs": [["day", "snow"]]})
    with pytest.raises(RecipeError, match="task.pairs names domain 'snow'; the recipe's domains: day, dusk"):
        fit(parse_recipe(data), tmp_path / "run", show_progress=False, log=lambda _: None)
    assert not (tmp_path / "run").exists()  # checked with the task's data, before any run directory is made


# ------------------------------------------------------------------------------------- synthetic conditions


def cond_config(root: Path, **options):
    return build(SyntheticRouteDataset.Config, {**{k: v for k, v in TINY_ROUTE.items() if k != "name"},
                                               "root": str(root), **options})


def test_conditions_are_frame_aligned_renderings_of_the_reference_poses(route_root):
    passes = {c: SyntheticRouteDataset(cond_config(route_root, condition=c)).load("test") for c in CONDITIONS}
    database = SyntheticRouteDataset(cond_config(route_root)).load("test")
    assert passes["day"].paths == database.paths  # day is the database pass itself
    images = {}
    for c, ds in passes.items():
        assert ds.names == database.names
        np.testing.assert_array_equal(ds.positions, database.positions)
        np.testing.assert_array_equal(ds.frames, database.frames)
        images[c] = torch.stack([ds[i][0] for i in range(len(ds))])
        assert images[c].shape == (20, 3, 32, 48)
    day = images["day"]
    means = {c: x.mean(dim=(0, 2, 3)) for c, x in images.items()}
    assert means["night"].mean() < 0.5 * means["day"].mean()                         # dark
    assert means["dusk"][0] / means["dusk"][2] > 1.5 * means["day"][0] / means["day"][2]  # a warm cast
    assert images["snow"].mean() > day.mean() and images["snow"].std() < day.std()   # bright, low contrast
    for c in ("dusk", "night", "snow"):
        assert (images[c] - day).abs().mean() > 0.1, c
    assert (route_root / "conditions" / "night" / "params.json").is_file()


def test_conditions_leave_the_route_and_its_cache_name_alone(route_root, tmp_path):
    base = cond_config(route_root)
    assert synthetic.route_params(cond_config(route_root, condition="snow")) == synthetic.route_params(base)
    assert synthetic.route_root(build(SyntheticRouteDataset.Config, {"condition": "dusk"})) == \
        synthetic.route_root(build(SyntheticRouteDataset.Config, {}))
    # A route written before any condition, then a condition rendered beside it: the route's files stay the same.
    other = tmp_path / "r2"
    synthetic.ensure_route(cond_config(other))
    before = {p: p.read_bytes() for p in sorted((other / "test").rglob("*")) if p.is_file()}
    SyntheticRouteDataset(cond_config(other, condition="dusk")).load("test")
    assert {p: p.read_bytes() for p in sorted((other / "test").rglob("*")) if p.is_file()} == before
    # Rendering is deterministic.
    again = tmp_path / "r3"
    SyntheticRouteDataset(cond_config(again, condition="dusk")).load("test")
    for p in sorted((other / "conditions" / "dusk").rglob("*.png")):
        assert p.read_bytes() == (again / p.relative_to(other)).read_bytes()


def test_condition_options(route_root, tmp_path):
    with pytest.raises(RecipeError, match="needs pass_name: database"):
        cond_config(route_root, pass_name="queries", condition="night")
    with pytest.raises(RecipeError, match="expected one of 'day', 'dusk', 'night', 'snow' or null, got 'fog'"):
        cond_config(route_root, condition="fog")
    assert SyntheticRouteDataset(cond_config(route_root, condition="snow")).short_name == "route snow"
    assert SyntheticRouteDataset(cond_config(route_root)).short_name == "route RGB"
    # A folder rendered by other parameters is refused with one line.
    folder = tmp_path / "r4"
    SyntheticRouteDataset(cond_config(folder, condition="night")).load("train")
    params = folder / "conditions" / "night" / "params.json"
    params.write_text(json.dumps({**json.loads(params.read_text()), "condition_version": 0}))
    with pytest.raises(DataError, match="condition_version=0"):
        SyntheticRouteDataset(cond_config(folder, condition="night")).load("train")


# ------------------------------------------------------------------------------------------------ side by side


def test_side_by_side_regroups_a_pairs_study(tmp_path, capsys):
    from domadapt_place.side_by_side import main, side_by_side

    def cell(mean, std=None):
        return {"pr_auc": {"mean": mean, "std": std, "n": 1 if std is None else 2}}

    study = {"name": "t", "title": "T", "seeds": [0, 1],
             "protocols": ["raw_a_b", "raw_b_a", "adapted_a_b", "adapted_b_a"], "metrics": ["pr_auc"],
             "variants": [{"name": "a_b", "label": "2 domains: a + b",
                           "table": {"adapted_a_b": cell(50.0, 1.0), "adapted_b_a": cell(40.0, 2.0)}},
                          {"name": "all", "label": "all domains",
                           "table": {"raw_a_b": cell(10.0, 0.5), "raw_b_a": cell(11.0, 0.5),
                                     "adapted_a_b": cell(60.0, 3.0), "adapted_b_a": cell(55.0, 4.0)}}]}
    text = side_by_side(study)
    assert "| database → queries | raw pixels | 2 domains: a + b | all domains |" in text
    assert "| a → b | 10.0 ± 0.5 | 50.0 ± 1.0 | 60.0 ± 3.0 |" in text
    assert "| b → a | 11.0 ± 0.5 | 40.0 ± 2.0 | 55.0 ± 4.0 |" in text
    (tmp_path / "study.json").write_text(json.dumps(study))
    assert main([str(tmp_path), "--column", "pairwise=*", "--column", "one=all:adapted"]) == 0
    out = capsys.readouterr().out
    assert "| database → queries | pairwise | one |" in out and "| a → b | 50.0 ± 1.0 | 60.0 ± 3.0 |" in out
