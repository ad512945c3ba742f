"""The segmentation task end to end: api.fit and api.evaluate on tiny synthetic driving scenes, the per-image CSV
against the table, the rows' layout, and bad input stopped before training with one line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from PIL import Image
from typer.testing import CliRunner

from domadapt.api import evaluate, fit
from domadapt.cli import app
from domadapt.errors import DataError, RecipeError
from domadapt.plugin import fused_conv
from domadapt.recipe import parse_recipe
from domadapt_segmentation.task import TABLE_TITLES, crop_rescale

SCENES = {"name": "synthetic_driving", "size": [32, 48], "train": 8, "val": 2, "test": 4}
TINY_MDI = {"name": "mdi", "ngf": 8, "nef": 8, "ndf": 8, "n_blocks": 1, "invariant_blocks": 1, "n_layers_d": 1}
MDI_LOSSES = {"adversarial": {}, "cycle": {"weight": 10.0}, "domain": {}, "ssim_disc": {"weight": 0.1},
              "triplet_divs": {"weight": 0.1}}
NO_TRAINING = {"device": "cpu", "epochs": 1, "decay_epochs": 0}
HEAD = {"epochs": 1, "batch_size": 4, "overlays": 2}
COLUMNS = list(TABLE_TITLES.values()) + ["avg", "mIoU"]


def recipe(task: dict | None = None, method: dict | None = None, losses: dict | None = None,
           train: dict | None = None, source: dict | None = None, target: dict | None = None) -> dict:
    """Plain recipe data; the passthrough method (nothing trained) unless ``method`` says otherwise."""
    return {"name": "seg", "seed": 0,
            "data": {"source": source or {**SCENES, "modality": "rgb"},
                     "target": target or {**SCENES, "modality": "thermal"},
                     "image_size": [32, 32], "load_size": [32, 48], "channels": 3},
            "method": method or {"name": "passthrough"}, "losses": losses or {}, "train": train or NO_TRAINING,
            "task": {"name": "segmentation", **HEAD, **(task or {})}}


def quiet_fit(data: dict, run_dir: Path):
    return fit(parse_recipe(data), run_dir, show_progress=False, log=lambda _: None)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def identity_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("seg") / "identity"
    result = quiet_fit(recipe(), run_dir)
    return run_dir, result


def test_rows_follow_table_two(identity_run):
    _, result = identity_run
    rows = result.task.rows
    assert list(rows) == ["source_only", "adapted", "target_only", "source_only.day", "adapted.day",
                          "target_only.day", "source_only.night", "adapted.night", "target_only.night"]
    for key, row in rows.items():
        assert [c for c in COLUMNS if c in row] == list(row) and {"unlab", "avg", "mIoU"} <= set(row), key
        assert all(0.0 <= v <= 100.0 for v in row.values()), key
    titles = result.task.row_titles
    assert titles["source_only"] == "Source only" and titles["adapted.night"] == "Passthrough (night)"


def test_the_class_average_is_the_mean_of_the_nine_columns(identity_run):
    _, result = identity_run
    for key, row in result.task.rows.items():
        present = [row[c] for c in TABLE_TITLES.values() if c in row]
        assert row["avg"] == pytest.approx(sum(present) / len(present), abs=1e-9), key


def test_accuracy_columns_are_recalls_unless_asked_for_the_conventions_own(identity_run, tmp_path):
    _, result = identity_run
    scores = result.task.details["results"]["mfnet"]["target_only"]["splits"]["test"]["scores"]
    row = result.task.rows["target_only"]
    assert row["car"] == pytest.approx(scores["recall"][1]) and row["unlab"] == pytest.approx(scores["recall"][0])
    assert row["mIoU"] == pytest.approx(scores["miou"])
    again = quiet_fit(recipe({"protocols": ["target_only"], "test_splits": ["test"], "accuracy": "convention"}),
                      tmp_path / "r")
    scores = again.task.details["results"]["mfnet"]["target_only"]["splits"]["test"]["scores"]
    assert scores["accuracy_is"] == "precision"  # the MFNet code's column-normalised "accuracy"
    assert again.task.rows["target_only"]["car"] == pytest.approx(scores["precision"][1])
    assert again.task.rows["target_only"]["mIoU"] == pytest.approx(row["mIoU"])


def test_repeats_give_a_spread(tmp_path):
    result = quiet_fit(recipe({"protocols": ["source_only"], "test_splits": ["test"], "repeats": 2}),
                       tmp_path / "r")
    row = result.task.rows["source_only"]
    assert "mIoU_std" in row and "avg_std" in row
    heads = result.task.details["results"]["mfnet"]["source_only"]["heads"]
    assert [h["seed"] for h in heads] == [0, 1]
    assert row["mIoU"] == pytest.approx(sum(h["splits"]["test"]["mIoU"] for h in heads) / 2)


def test_identity_adapted_equals_source_only(identity_run):
    # With the passthrough method, "adapted" trains on the same raw source images with the same seed.
    _, result = identity_run
    rows = result.task.rows
    for suffix in ("", ".day", ".night"):
        assert rows[f"adapted{suffix}"] == rows[f"source_only{suffix}"]


def test_per_image_csv_lists_every_image_once_per_protocol_and_split(identity_run):
    run_dir, _ = identity_run
    rows = read_csv(run_dir / "segmentation" / "per_image.csv")
    assert len(rows) == 3 * (4 + 2 + 2)  # three protocols, the test split and its day and night halves
    day = {r["name"] for r in rows if r["split"] == "test_day"}
    night = {r["name"] for r in rows if r["split"] == "test_night"}
    assert day and night and not day & night
    assert day | night == {r["name"] for r in rows if r["split"] == "test"}


def test_per_image_pixel_accuracy_averages_to_the_splits_under_rtfnet(tmp_path):
    # Under the RTFNet convention every pixel counts, and every scene has the same size: the split's pixel accuracy
    # is the mean of its images'. (Under MFNet's, unlabeled ground truth is left out, so images weigh unequally.)
    run_dir = tmp_path / "r"
    result = quiet_fit(recipe({"protocols": ["target_only"], "convention": "rtfnet"}), run_dir)
    rows = read_csv(run_dir / "segmentation" / "per_image.csv")
    for split in ("test", "test_day", "test_night"):
        mine = [float(r["pixel_accuracy"]) for r in rows if r["split"] == split]
        scores = result.task.details["results"]["mfnet"]["target_only"]["splits"][split]["scores"]
        assert sum(mine) / len(mine) == pytest.approx(scores["pixel_accuracy"], abs=1e-6)


def test_overlays_and_metrics_json(identity_run):
    run_dir, result = identity_run
    for split in ("test", "test_day", "test_night"):
        with Image.open(run_dir / "segmentation" / f"overlays_{split}.png") as im:
            assert im.width > 200 and im.height > 100
    saved = json.loads((run_dir / "metrics.json").read_text())
    assert saved["rows"]["target_only"]["mIoU"] == pytest.approx(result.task.rows["target_only"]["mIoU"])
    cm = saved["details"]["results"]["mfnet"]["target_only"]["splits"]["test"]["confusion_matrix"]
    assert sum(map(sum, cm)) == 4 * 32 * 48  # every pixel of the four native-size test scenes, once


def test_several_nets_key_rows_by_net(tmp_path):
    result = quiet_fit(recipe({"net": ["mfnet", "segnet"], "protocols": ["source_only"],
                               "test_splits": ["test"]}), tmp_path / "r")
    assert list(result.task.rows) == ["mfnet:source_only", "segnet:source_only"]
    assert result.task.row_titles["segnet:source_only"] == "SegNet Source only"


@pytest.fixture(scope="module")
def mdi_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("seg") / "mdi"
    data = recipe({"protocols": ["adapted"], "test_splits": ["test", "test_night"]}, method=TINY_MDI,
                  losses=MDI_LOSSES, train={"device": "cpu", "epochs": 1, "decay_epochs": 0, "batch_size": 2})
    return run_dir, quiet_fit(data, run_dir)


def test_mdi_heads_learn_from_one_channel_invariant_images(mdi_run):
    _, result = mdi_run
    info = result.task.details["results"]["mfnet"]["adapted"]
    assert info["input_channels"] == 1 and info["input_size"] == [32, 48]  # native size, not the 32x32 crops
    assert result.task.row_titles["adapted"] == "MDI"


def test_eval_reproduces_fit_exactly(mdi_run, tmp_path):
    run_dir, result = mdi_run
    again = evaluate(run_dir, out=tmp_path / "again.json", log=lambda _: None)
    assert again.rows == result.task.rows


def test_cli_eval_task_segmentation(mdi_run, tmp_path):
    run_dir, result = mdi_run
    out = tmp_path / "again.json"
    res = CliRunner().invoke(app, ["eval", "--task", "segmentation", "--run", str(run_dir), "--out", str(out),
                                   "--set", "task.protocols=[adapted]", "-q"])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["rows"]["adapted"] == pytest.approx(result.task.rows["adapted"])


# ------------------------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("task, fragment", [
    ({"net": "unet"}, "unknown head 'unet'"),
    ({"protocols": ["adapted", "oracle"]}, "unknown protocol 'oracle'"),
    ({"test_splits": ["train"]}, "train_split 'train' is also in test_splits"),
    ({"encode_size": "full"}, "encode_size 'full'"),
    ({"convention": "voc"}, "convention"),
    ({"patience": 3}, "patience 3 needs a held-out share of the train split; set val_fraction"),
    ({"val_fraction": 0.6}, "val_fraction"),
])
def test_bad_task_options_stop_before_the_run_directory(tmp_path, task, fragment):
    with pytest.raises(RecipeError, match=fragment):
        quiet_fit(recipe(task), tmp_path / "r")
    assert not (tmp_path / "r").exists()


def test_a_source_without_masks_is_one_line(tmp_path):
    shapes = {"name": "synthetic_shapes"}
    with pytest.raises((DataError, RecipeError)) as err:
        quiet_fit(recipe(source=shapes, target=shapes), tmp_path / "r")
    assert "\n" not in str(err.value)
    assert not (tmp_path / "r").exists()


def test_a_split_the_source_lacks_is_named(tmp_path):
    with pytest.raises(RecipeError, match=r"has no split 'test_dusk'"):
        quiet_fit(recipe({"test_splits": ["test", "test_dusk"]}), tmp_path / "r")


def test_a_held_out_share_selects_the_best_epoch_and_records_the_curve(tmp_path):
    lines: list[str] = []
    result = fit(parse_recipe(recipe({"protocols": ["target_only"], "test_splits": ["test"], "epochs": 5,
                                      "val_fraction": 0.25, "patience": 2})),
                 tmp_path / "r", show_progress=False, log=lines.append)
    head = result.task.details["results"]["mfnet"]["target_only"]["heads"][0]
    assert (head["train_images"], head["held_out_images"]) == (6, 2)  # 8 train scenes, the last 2 held out
    curve = head["curve"]
    assert [c[0] for c in curve] == list(range(1, head["epochs"] + 1))
    scores = [c[2] for c in curve]
    assert head["best_held_out_miou"] == pytest.approx(max(scores), abs=1e-3)
    assert scores[head["best_epoch"] - 1] == max(scores) and max(scores) not in scores[: head["best_epoch"] - 1]
    if head["stopped"] == "patience":
        assert head["epochs"] - head["best_epoch"] == 2 and head["epochs"] < 5
    else:
        assert head["epochs"] == 5 and head["stopped"] == "budget"
    said = [line for line in lines if "best held-out mIoU" in line]
    assert len(said) == 1 and f"at epoch {head['best_epoch']} of {head['epochs']}" in said[0]


def test_the_heads_layout_changes_float_rounding_only(tmp_path, monkeypatch):
    """task.channels_last trains and scores the heads channels_last (or contiguous); the curves agree up to float
    rounding, and each run's heads are laid out as asked."""
    from domadapt import head_training
    seen: list = []
    original = head_training.HeadTraining.__init__

    def spy(self, *args, **kwargs):
        original(self, *args, **kwargs)
        seen.append(self.layout)

    monkeypatch.setattr(head_training.HeadTraining, "__init__", spy)
    curves = {}
    for layout in (True, False):
        result = quiet_fit(recipe({"protocols": ["target_only"], "test_splits": ["test"], "epochs": 2,
                                   "val_fraction": 0.25, "channels_last": layout, "mixed_precision": False}),
                           tmp_path / str(layout))
        curves[layout] = result.task.details["results"]["mfnet"]["target_only"]["heads"][0]["curve"]
    assert seen == [torch.channels_last, torch.contiguous_format]
    for a, b in zip(curves[True], curves[False]):
        assert a[0] == b[0] and a[1] == pytest.approx(b[1], rel=1e-3) and a[2] == pytest.approx(b[2], abs=0.5)


def test_epochs_by_net_gives_a_head_its_own_budget(tmp_path):
    result = quiet_fit(recipe({"net": ["mfnet", "segnet"], "protocols": ["target_only"], "test_splits": ["test"],
                               "epochs": 1, "epochs_by_net": {"segnet": 3, "segnet_vgg16": 5}}), tmp_path / "r")
    heads = result.task.details["results"]
    assert heads["mfnet"]["target_only"]["heads"][0]["epochs"] == 1
    assert heads["segnet"]["target_only"]["heads"][0]["epochs"] == 3
    with pytest.raises(RecipeError, match=r"task.*epochs_by_net.*'segnett'"):
        quiet_fit(recipe({"epochs_by_net": {"segnett": 3}}), tmp_path / "bad")
    with pytest.raises(RecipeError, match=r"epochs_by_net.segnet 0 must be a whole number of at least 1"):
        quiet_fit(recipe({"epochs_by_net": {"segnet": 0}}), tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_the_disk_cache_gives_the_in_memory_results_and_is_reused(tmp_path):
    """task.cache disk (or auto beyond memory_budget_gb): the training inputs written once to memory-mapped files
    under the run, the heads' curves and rows equal to in memory, the files reused by an eval into the same folder
    when the inputs are the same, and other inputs never read from an old cache."""
    from domadapt_segmentation.inputs import training_bytes

    assert training_bytes(784, (3, 480, 640)) == 784 * (2 * 3 * 480 * 640 + 480 * 640)  # MFNet's: about 1.6 GiB
    task = {"protocols": ["source_only", "target_only"], "test_splits": ["test"], "epochs": 2, "val_fraction": 0.25}
    results, lines = {}, {}
    for cache in ("memory", "disk", "auto"):
        said: list[str] = []
        results[cache] = fit(parse_recipe(recipe({**task, "cache": cache, "memory_budget_gb": 0.0})),
                             tmp_path / cache, show_progress=False, log=said.append)
        lines[cache] = said
    mem, disk = (results[c].task for c in ("memory", "disk"))
    assert disk.rows == mem.rows and results["auto"].task.rows == mem.rows
    for protocol in task["protocols"]:
        curves = [r.details["results"]["mfnet"][protocol]["heads"][0]["curve"] for r in (mem, disk)]
        assert curves[0] == curves[1]
    folder = tmp_path / "disk" / "segmentation" / "cache"
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        f"{p}_train_{k}" for p in task["protocols"] for k in ("x.npy", "y.npy", "key.json"))
    assert not (tmp_path / "memory" / "segmentation" / "cache").exists()
    assert sum("written to the cache" in line for line in lines["disk"]) == 2
    # An eval writes its own files, its cache too; evaluated again into the same folder, it reads that cache.
    said = []
    first = evaluate(tmp_path / "disk", out=tmp_path / "again.json", log=said.append)
    assert first.rows == disk.rows and sum("written to the cache" in line for line in said) == 2
    folder = tmp_path / "again" / "segmentation" / "cache"
    stamps = {p: p.stat().st_mtime_ns for p in folder.glob("*.npy")}
    said = []
    assert evaluate(tmp_path / "disk", out=tmp_path / "again.json", log=said.append).rows == disk.rows
    assert sum("read from the cache" in line for line in said) == 2
    assert {p: p.stat().st_mtime_ns for p in folder.glob("*.npy")} == stamps
    # Other inputs (here: other source scenes) do not match the cache's key: that protocol's is written anew.
    said = []
    evaluate(tmp_path / "disk", out=tmp_path / "again.json", log=said.append, overrides=["data.source.seed=5"])
    assert sum("written to the cache" in line for line in said) == 1 and sum("read from" in line for line in said) == 1


def test_a_held_out_share_that_leaves_less_than_a_batch_is_one_line(tmp_path):
    with pytest.raises(DataError, match=r"holding out 2 \(task.val_fraction 0.25\) leaves 6, fewer than "
                                        r"task.batch_size 8"):
        quiet_fit(recipe({"protocols": ["target_only"], "test_splits": ["test"], "val_fraction": 0.25,
                          "batch_size": 8}),
                  tmp_path / "r")


# ------------------------------------------------------------------------------------------------- the crop


def test_crop_rescale_keeps_ids_and_the_pairing():
    h, w = 20, 30
    codes = torch.arange(h * w).reshape(h, w)
    x = codes.float().unsqueeze(0)
    mask = codes.clone()
    g = torch.Generator().manual_seed(0)
    seen = set()
    for _ in range(10):
        xc, mc = crop_rescale(x, mask, 0.1, g)
        assert xc.shape == (1, h, w) and mc.shape == (h, w) and mc.dtype == torch.long
        assert set(mc.unique().tolist()) <= set(codes.flatten().tolist())
        # the crop never cuts more than 10 % at a side: the centre pixel survives
        assert (mc == codes[h // 2, w // 2]).any()
        seen.add((int(mc[0, 0]), int(mc[-1, -1])))
    assert len(seen) > 1
    same_x, same_m = crop_rescale(x, mask, 0.0, g)
    assert same_x is x and same_m is mask


def test_cli_fit_on_a_missing_mfnet_root_is_one_line_and_no_run_directory(tmp_path):
    import yaml

    root = tmp_path / "nowhere"
    data = recipe(source={"name": "mfnet_rgbt", "root": str(root), "modality": "rgb"},
                  target={"name": "mfnet_rgbt", "root": str(root), "modality": "thermal"})
    path = tmp_path / "r.yaml"
    path.write_text(yaml.safe_dump(data))
    res = CliRunner().invoke(app, ["fit", str(path), "--out", str(tmp_path / "run"), "-q"])
    assert res.exit_code == 1
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "MFNet root" in lines[0] and "does not exist" in lines[0], res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "run").exists()


def test_a_label_with_an_id_outside_the_classes_stops_fit_naming_the_file(tmp_path):
    import numpy as np

    root = tmp_path / "mf"
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    for i, name in enumerate(["a", "b", "c", "d", "e", "f"]):
        Image.fromarray(np.full((32, 48, 4), 40 * i, dtype=np.uint8)).save(root / "images" / f"{name}.png")
        label = np.zeros((32, 48), dtype=np.uint8)
        label[0, 0] = 12 if name == "e" else 1
        Image.fromarray(label).save(root / "labels" / f"{name}.png")
    (root / "train.txt").write_text("a\nb\nc\nd\n")
    (root / "test.txt").write_text("e\nf\n")
    data = recipe({"test_splits": ["test"]}, source={"name": "mfnet_rgbt", "root": str(root), "modality": "rgb"},
                  target={"name": "mfnet_rgbt", "root": str(root), "modality": "thermal"})
    with pytest.raises(DataError, match=r"e\.png holds class id 12"):
        quiet_fit(data, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_fast_inference_predicts_what_the_plain_head_predicts(tmp_path):
    task = {"protocols": ["target_only"], "test_splits": ["test"], "epochs": 2}
    fast = quiet_fit(recipe({**task, "fast_inference": True}), tmp_path / "fast")
    plain = quiet_fit(recipe({**task, "fast_inference": False}), tmp_path / "plain")

    def matrix(result):
        cm = result.task.details["results"]["mfnet"]["target_only"]["splits"]["test"]["confusion_matrix"]
        return torch.tensor(cm)
    a, b = matrix(fast), matrix(plain)
    assert int(a.sum()) == int(b.sum()) == 4 * 32 * 48
    # The same head (same seed, same training); only rounding differs: at most 1 % of the pixels change class.
    assert int((a - b).abs().sum()) // 2 <= 0.01 * int(a.sum())


def test_a_bf16_run_scores_on_every_cpu_and_says_how(tmp_path):
    # On CPUs whose oneDNN refuses the fused bf16 primitive (AVX2-only), the prepared bf16 heads fall back to plain
    # bf16 convolutions instead of failing at scoring time; the log says which path ran and why.
    lines: list[str] = []
    data = recipe({"protocols": ["target_only"], "test_splits": ["test"]},
                  train={**NO_TRAINING, "precision": "bf16"})
    result = fit(parse_recipe(data), tmp_path / "bf16", show_progress=False, log=lines.append)
    cm = torch.tensor(result.task.details["results"]["mfnet"]["target_only"]["splits"]["test"]["confusion_matrix"])
    assert int(cm.sum()) == 4 * 32 * 48
    said = [line for line in lines if line.startswith("segmentation heads scored")]
    assert len(said) == 1 and "bf16, channels_last" in said[0]
    fused = fused_conv(torch.bfloat16)
    assert ("with fused oneDNN convolutions" in said[0]) == fused.available
    if not fused.available:
        assert f"with plain convolutions: {fused.reason}" in said[0]
    assert sum("precision bf16" in line for line in lines) == 1  # the trainer's line, once


def test_the_memory_check_counts_the_heads_inputs_and_names_the_cache(tmp_path, monkeypatch):
    """fit refuses, before training, a run whose training inputs held in memory exceed the free memory, naming
    task.cache; on disk they do not count; --force-memory runs it anyway."""
    from domadapt.errors import ResourceError
    from domadapt.train import memory
    from domadapt_segmentation.task import SegmentationTask

    task = SegmentationTask(SegmentationTask.Config(protocols=["source_only", "target_only"], cache="memory"))
    source = recipe()["data"]["source"]
    from domadapt.config import build
    from domadapt_segmentation.synthetic import SyntheticDrivingDataset

    scenes = SyntheticDrivingDataset(build(SyntheticDrivingDataset.Config, {k: v for k, v in source.items()
                                                                           if k != "name"}))
    est = task.memory_estimate(scenes, scenes, 3, [32, 32])          # encode_size native: the scenes' 32 x 48
    assert est.nbytes == 8 * (2 * 3 * 32 * 48 + 32 * 48) and "8 images of 3x32x48" in est.what
    recipe_size = SegmentationTask(SegmentationTask.Config(cache="memory", encode_size=None))
    assert recipe_size.memory_estimate(scenes, scenes, 1, [32, 32]).nbytes == 8 * (2 * 1 * 32 * 32 + 32 * 32)
    disk = SegmentationTask(SegmentationTask.Config(cache="disk"))
    assert disk.memory_estimate(scenes, scenes, 3, [32, 32]) is None
    # Free memory between one training step (about 60 KiB here) and the inputs (84 KiB): only the task is refused.
    monkeypatch.setattr(memory, "available_memory", lambda device: (72_000, "free (test)"))
    with pytest.raises(ResourceError, match=r"task 'segmentation' would hold about .*the source_only training "
                                            r"inputs: 8 images of 3x32x48 held in memory.*set task.cache: disk"):
        quiet_fit(recipe({"cache": "memory", "encode_size": "native"}), tmp_path / "r")
    assert not (tmp_path / "r").exists()
    quiet_fit(recipe({"cache": "disk"}), tmp_path / "disk")          # nothing held in memory: runs
    fit(parse_recipe(recipe({"cache": "memory"})), tmp_path / "forced", show_progress=False, log=lambda _: None,
        force_memory=True)
