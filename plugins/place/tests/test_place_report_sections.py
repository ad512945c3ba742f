"""The place recognition task's section of the run report: the accuracy-vs-distance plot and the query / match
grids of a tiny real run (api.fit on a synthetic route), the curve redrawn from metrics.json when the run wrote
no plot, and the HTML report that holds them."""

from __future__ import annotations

import copy
import html
import json
from pathlib import Path

import pytest

from domadapt.testing import report_figure_size, saved_task_result
from domadapt.api import fit
from domadapt.config import build
from domadapt.recipe import parse_recipe
from domadapt.report import write_report
from domadapt.tasks import TaskResult
from domadapt_place.synthetic import SyntheticRouteDataset, ensure_route
from domadapt_place.task import PlaceRecognitionTask

# 45 m of route, 32x48 px; DenseVLAD small enough for two CPU cores (one SIFT scale, 8 words, no PCA).
ROUTE = {"name": "synthetic_route", "route_length": 45.0, "ref_spacing": 3.0, "query_spacing": 2.5,
         "image_size": [32, 48]}
DENSEVLAD = {"name": "densevlad", "k": 8, "image_size": 32, "bin": 4, "scales": [1.0], "pca_dim": None,
             "whiten": False, "max_train_descriptors": 3000}




@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("route") / "r"
    ensure_route(build(SyntheticRouteDataset.Config, {**{k: v for k, v in ROUTE.items() if k != "name"},
                                                     "root": str(root), "pass_name": "database"}))
    data = {"name": "place", "seed": 0,
            "data": {"source": {**ROUTE, "root": str(root), "pass_name": "database"},
                     "target": {**ROUTE, "root": str(root), "pass_name": "queries"},
                     "image_size": [32, 48], "channels": 1},
            "method": {"name": "passthrough"}, "losses": {}, "train": {"device": "cpu", "epochs": 1, "decay_epochs": 0},
            "task": {"name": "place_recognition", "descriptor": DENSEVLAD, "grid_queries": 3,
                     "protocols": ["raw", "adapted"], "directions": ["ab", "ba"]}}
    run_dir = tmp_path_factory.mktemp("place_report") / "run"
    fit(parse_recipe(data), run_dir, show_progress=False, log=lambda _: None)
    return run_dir



def test_the_plot_and_every_rows_grid_with_their_passes(tiny_run):
    result = saved_task_result(tiny_run)
    sections = PlaceRecognitionTask().report_sections(result, tiny_run)
    assert len(sections) == 1 and sections[0].title == result.title
    figures = sections[0].figures
    assert [f.path for f in figures] == [tiny_run / "place" / "accuracy_vs_distance.png"] + \
        [tiny_run / "place" / f"{k}_matches.png" for k in result.rows]
    for fig in figures:
        assert fig.caption and min(report_figure_size(fig)) > 50
    curve = figures[0].caption
    assert "Top-1 accuracy against the distance threshold" in curve and "x, the distance allowed (m)" in curve
    for key, title in result.row_titles.items():
        assert title in curve
    grids = {k: f.caption for k, f in zip(result.rows, figures[1:])}
    assert grids["raw_ab"].startswith("raw, A→B: ") and "reference map: " in grids["raw_ab"]
    assert "queries: " in grids["raw_ab"] and "green within 10 m" in grids["raw_ab"]
    assert grids["adapted_ba"].startswith("passthrough, B→A: ")
    assert sections[0].text and "_queries.csv" in sections[0].text[0]


def test_without_pngs_the_curve_is_redrawn_from_the_details(tiny_run, tmp_path):
    data = copy.deepcopy(json.loads((tiny_run / "metrics.json").read_text()))
    data["details"].pop("accuracy_png")
    for key in data["rows"]:
        data["details"][key].pop("grid_png")
    sections = PlaceRecognitionTask().report_sections(TaskResult.from_dict(data), tmp_path)  # no place/ folder
    (fig,) = sections[0].figures
    assert fig.path is None and "Redrawn from metrics.json" in fig.caption
    width, height = report_figure_size(fig)
    assert (width, height) == (600, 400)


def test_nothing_to_show_no_section(tmp_path):
    result = TaskResult("place_recognition", {"raw_ab": {"R@1": 50.0}}, {"raw_ab": {"descriptor": "bow"}})
    assert PlaceRecognitionTask().report_sections(result, tmp_path) == []


def test_the_report_holds_the_section(tiny_run):
    text = write_report(tiny_run).read_text()
    assert html.escape(saved_task_result(tiny_run).title) in text
    assert "queries and their matches" in text and "could not draw its report section" not in text
