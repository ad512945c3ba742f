"""The segmentation task's section of the run report: the overlay grids of a tiny real run (api.fit on synthetic
driving scenes), each with its class legend, and per net and split the per-class IoU bars of every protocol drawn
from metrics.json; the HTML report that holds them."""

from __future__ import annotations

import html
from pathlib import Path

import pytest

from domadapt.testing import report_figure_size, saved_task_result
from domadapt.api import fit
from domadapt.recipe import parse_recipe
from domadapt.report import write_report
from domadapt.tasks import TaskResult
from domadapt_segmentation.task import SegmentationTask

SCENES = {"name": "synthetic_driving", "size": [32, 48], "train": 8, "val": 2, "test": 4}
TASK = {"epochs": 1, "batch_size": 4, "overlays": 2, "repeats": 2, "test_splits": ["test", "test_night"]}



@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    data = {"name": "seg", "seed": 0,
            "data": {"source": {**SCENES, "modality": "rgb"}, "target": {**SCENES, "modality": "thermal"},
                     "image_size": [32, 32], "load_size": [32, 48], "channels": 3},
            "method": {"name": "passthrough"}, "losses": {}, "train": {"device": "cpu", "epochs": 1, "decay_epochs": 0},
            "task": {"name": "segmentation", **TASK}}
    run_dir = tmp_path_factory.mktemp("seg_report") / "run"
    fit(parse_recipe(data), run_dir, show_progress=False, log=lambda _: None)
    return run_dir


def _task() -> SegmentationTask:
    return SegmentationTask(SegmentationTask.Config(**TASK))



def test_overlays_with_their_legend_and_iou_bars_per_split(tiny_run):
    result = saved_task_result(tiny_run)
    sections = _task().report_sections(result, tiny_run)
    assert len(sections) == 1 and sections[0].title == result.title
    figures = sections[0].figures
    assert [f.path for f in figures[:2]] == [tiny_run / "segmentation" / f"overlays_{s}.png"
                                              for s in ("test", "test_night")]
    overlay = figures[0].caption
    assert "target test split, 2 of its 4 images" in overlay and "ground truth" in overlay
    assert "(Source only, Passthrough, Target only; the MFNet head of seed 0)" in overlay
    assert "legend under the grid names the colour of every class" in overlay
    bars = figures[2:]
    assert len(bars) == 2 and all(f.png is not None for f in bars)
    assert "target test split (4 images): per-class IoU" in bars[0].caption
    assert "target test_night split" in bars[1].caption
    assert "summed over the 2 heads" in bars[0].caption and "x: the class; y: its intersection" in bars[0].caption
    for fig in figures:
        width, height = report_figure_size(fig)
        assert width > 300 and height > 150


def test_without_the_overlay_files_the_bars_remain(tiny_run, tmp_path):
    sections = _task().report_sections(saved_task_result(tiny_run), tmp_path)  # a folder without segmentation/
    figures = sections[0].figures
    assert len(figures) == 2 and all(f.path is None and "per-class IoU" in f.caption for f in figures)


def test_one_head_and_a_protocol_without_scores(tmp_path):
    scores = {"iou": [None, 50.0, None], "miou": 25.0}
    details = {"convention": "rtfnet", "nets": ["mfnet"], "classes": ["unlabeled", "car", "person"],
               "results": {"mfnet": {"source_only": {"heads": [{"seed": 0}],
                                                     "splits": {"test": {"test_size": 3, "scores": scores}}},
                                     "target_only": {"splits": {"test": {"test_size": 3}}}}}}
    result = TaskResult("segmentation", {"source_only": {"mIoU": 25.0}}, details, title="Segmentation")
    (fig,) = _task().report_sections(result, tmp_path)[0].figures
    assert "the confusion matrix of the split" in fig.caption and "MFNet code's convention" not in fig.caption
    assert min(report_figure_size(fig)) > 100
    assert _task().report_sections(TaskResult("segmentation", {}, {}), tmp_path) == []


def test_the_report_holds_the_section(tiny_run):
    text = write_report(tiny_run).read_text()
    assert html.escape(saved_task_result(tiny_run).title) in text
    assert "per-class IoU" in text and "could not draw its report section" not in text
