"""The HTML run report: written by fit and refreshed while training, `domadapt report` for one run or several,
self-contained, the table's cells the terminal's, the task's sections through the task contract."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from domadapt.api import fit
from domadapt.cli import app
from domadapt.errors import RunDirError
from domadapt.recipe import parse_recipe
from domadapt.report import write_report
from domadapt.report.plots import loss_families
from domadapt.tasks import ReportFigure, ReportSection, Task, TaskResult
from domadapt.testing import tiny_recipe_data


def _tiny(**train):
    data = tiny_recipe_data()
    data["train"] = {**data["train"], "report": True, "sample_every": 3, **train}
    return data


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("report") / "run"
    fit(parse_recipe(_tiny()), path, show_progress=False)
    return path


def _images(html: str) -> list[str]:
    return re.findall(r'<img[^>]* src="([^"]+)"', html)


def test_fit_writes_a_self_contained_report(run):
    html = (run / "report.html").read_text()
    srcs = _images(html)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)  # nothing to fetch
    for s in srcs:
        assert base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert "http://" not in html and "https://" not in html and "<script" not in html
    # The sample grids of every sample step (12 steps, every 3rd), newest first, with their rows named.
    steps = [int(m) for m in re.findall(r"samples at step (\d+)", html)]
    assert steps == [12, 9, 6, 3]
    assert "one plot per loss" in html.lower() and "cycle over steps" in html and "lr over steps" in html
    assert "name: tiny" in html  # the recipe
    assert 'http-equiv="refresh"' not in html  # the final report does not reload itself


def test_loss_families_pair_the_two_directions_of_each_loss():
    fam = loss_families(["step", "lr", "cycle_A", "cycle_B", "D_A", "D_B", "G_total", "reconstruction_all",
                         "adversarial_idt_A", "adversarial_A", "pairs_per_s"])
    assert fam == {"cycle": [("cycle_A", "A"), ("cycle_B", "B")], "D": [("D_A", "A"), ("D_B", "B")],
                   "G_total": [("G_total", "")], "reconstruction": [("reconstruction_all", "all")],
                   "adversarial": [("adversarial_idt_A", "idt_A"), ("adversarial_A", "A")]}


def test_the_live_report_reloads_itself_and_the_refresh_stays_within_its_time_budget(tmp_path, monkeypatch):
    from domadapt.report import live as live_mod

    calls = []
    real = live_mod.write_report
    monkeypatch.setattr(live_mod, "write_report", lambda *a, **k: calls.append(k) or real(*a, **k))
    clock = {"t": 0.0}
    monkeypatch.setattr(live_mod.time, "perf_counter", lambda: clock["t"])
    run = tmp_path / "run"
    run.mkdir()
    (run / "recipe.yaml").write_text(yaml.safe_dump(_tiny()))
    live = live_mod.LiveReport(run, budget=0.02)
    live.refresh()  # the first sample step: written
    assert len(calls) == 1 and calls[0]["live"]
    assert 'http-equiv="refresh"' in (run / "report.html").read_text()
    live.last_cost = 1.0  # a refresh took 1 s: the next waits for 50 s of training
    clock["t"] = 10.0
    live.refresh()
    assert len(calls) == 1
    clock["t"] = 51.0
    live.refresh()
    assert len(calls) == 2


def test_report_cli_for_one_run_and_for_several(run, tmp_path):
    res = CliRunner().invoke(app, ["report", str(run), "--out", str(tmp_path / "one.html")])
    assert res.exit_code == 0, res.output
    other = tmp_path / "other"
    fit(parse_recipe(_tiny(lr=1e-3)), other, show_progress=False)
    res = CliRunner().invoke(app, ["report", str(run), str(other), "--out", str(tmp_path / "both.html")])
    assert res.exit_code == 0, res.output
    html = (tmp_path / "both.html").read_text()
    assert "2 runs compared" in html and "What differs between the runs" in html
    assert "train.lr" in html  # the one recipe key that differs
    assert len(re.findall(r"samples at step 12", html)) == 2  # the newest grids side by side


def test_report_refuses_what_is_not_a_run_in_one_line(tmp_path):
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 1 and "not a run directory" in res.output and "Traceback" not in res.output
    with pytest.raises(RunDirError, match=r"\.html"):
        write_report(tmp_path, out=tmp_path / "r.txt")


class _FigureTask(Task):
    """A third-party task's section: one figure drawn from its details, one file it wrote."""

    report_figures = (("curve_*.png", "a curve the task wrote"),)

    def report_sections(self, result, files):
        sections = super().report_sections(result, files)
        from domadapt.report.plots import line_plot
        png = line_plot([("x", [0, 1], [result.details["a"], result.details["b"]])], "from the details")
        return sections + [ReportSection("drawn", [ReportFigure("drawn from details", png=png)], ["a note"])]


def test_a_tasks_sections_come_through_the_task_contract(tmp_path, monkeypatch):
    from domadapt.report.plots import line_plot

    result = TaskResult("figure_task", {"adapted": {"acc": 50.0}}, {"a": 1.0, "b": 2.0}, title="Figure task")
    (tmp_path / "curve_1.png").write_bytes(line_plot([("y", [0, 1], [1, 2])], "c"))
    sections = _FigureTask().report_sections(result, tmp_path)
    assert [s.title for s in sections] == ["Figure task", "drawn"]
    assert sections[0].figures[0].path == tmp_path / "curve_1.png"
    assert sections[1].figures[0].png[:4] == b"\x89PNG" and sections[1].text == ["a note"]


def test_the_table_cells_are_the_terminals(run, tmp_path):
    result = TaskResult("t", {"source_only": {"acc": 55.25, "acc_std": 9.44}, "adapted": {"acc": 64.2}},
                        title="T")
    metrics = {"recipe": "tiny", "method": "mdi", **result.to_dict()}
    (run / "metrics.json").write_text(json.dumps(metrics))
    try:
        html = write_report(run, out=tmp_path / "r.html").read_text()
    finally:
        (run / "metrics.json").unlink()
    cells = re.findall(r'<td class="num" data-protocol="(\w+)" data-metric="(\w+)">([^<]*)</td>', html)
    _, rows = result.grid("mdi")
    assert [c[2] for c in cells] == [cell for _, row in rows for cell in row] == ["55.2 ± 9.4", "64.2"]
    assert "Adapted (mdi)" in html


def test_an_epochs_last_step_keeps_its_training_and_its_validation_record(tmp_path):
    from domadapt.report import load_run

    data = tiny_recipe_data()
    data["train"] = {**data["train"], "val_fraction": 0.25, "log_every": 2}  # 4 steps an epoch: its last logs both
    run = fit(parse_recipe(data), tmp_path / "val", show_progress=False).run_dir
    records = load_run(run).records
    train = [r["step"] for r in records if "G_total" in r]
    val = [r["step"] for r in records if "val_criterion" in r]
    steps_per_epoch = val[0]
    assert val == [steps_per_epoch * (e + 1) for e in range(len(val))] and len(val) == 2
    assert set(val) <= set(train)  # the training terms at those steps are kept too
    assert [r["step"] for r in records] == sorted(r["step"] for r in records)
