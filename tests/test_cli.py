"""The CLI end to end on the tiny generated recipe: exit codes, stdout and stderr apart, never a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from domadapt.cli import app
from domadapt.testing import tiny_recipe_data

runner = CliRunner()


@pytest.fixture
def recipe_file(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(tiny_recipe_data()))
    return path


def _ok(result):
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    return result


def _fails(result, *needles):
    assert result.exit_code == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    for needle in needles:
        assert needle in result.stderr, result.stderr
    return result


def test_fit_writes_a_run_and_never_overwrites_it_silently(tmp_path, recipe_file):
    out = tmp_path / "run"
    res = _ok(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--quiet"]))
    assert "trained mdi" in res.stdout
    saved = yaml.safe_load((out / "recipe.yaml").read_text())
    assert saved["train"]["beta1"] == 0.5 and saved["losses"]["adversarial"]["mode"] == "lsgan"
    assert (out / "checkpoints" / "last.pt").is_file()
    assert sorted(p.name for p in (out / "samples").iterdir())[0] == "step_0000003.png"
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == 12
    before = (out / "metrics.jsonl").read_text()
    _fails(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--quiet"]), "exists", "--resume",
           "--force")
    assert (out / "metrics.jsonl").read_text() == before  # nothing was touched
    # Resuming a finished run has nothing left to do and keeps the run as it was.
    _ok(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--resume", "--quiet"]))
    assert (out / "metrics.jsonl").read_text() == before
    # A resumed run must use the recipe it was started with.
    _fails(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--resume", "--quiet",
                               "--set", "losses.cycle.weight=3"]), "losses.cycle.weight")
    _ok(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--force", "--quiet",
                            "--set", "train.epochs=1", "--set", "train.decay_epochs=0"]))
    assert json.loads((out / "metrics.jsonl").read_text().splitlines()[-1])["step"] == 6


def test_fit_refuses_to_force_over_a_folder_that_is_not_a_run(tmp_path, recipe_file):
    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.tex").write_text("do not delete")
    _fails(runner.invoke(app, ["fit", str(recipe_file), "--out", str(out), "--force", "--quiet"]),
           "not a run directory")
    assert (out / "thesis.tex").read_text() == "do not delete"


def test_recipes_check_reports_the_key_path(recipe_file):
    res = _ok(runner.invoke(app, ["recipes", "check", str(recipe_file)]))
    assert res.stdout.startswith("ok: tiny")
    _fails(runner.invoke(app, ["recipes", "check", str(recipe_file), "--set", "train.epohcs=3"]), "train.epohcs",
           "accepted keys")
    _fails(runner.invoke(app, ["recipes", "check", str(recipe_file), "--set", "losses.adversarial.mode=wgan"]),
           "losses.adversarial.mode", "'lsgan'")
    _fails(runner.invoke(app, ["recipes", "check", str(recipe_file), "--set", "method={name: cyclegan, ngf: 4, n_layers_d: 2}"]),
           "domain", "cyclegan")


def test_bad_yaml_gives_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntrain: {epochs: 2\n")
    _fails(runner.invoke(app, ["recipes", "check", str(bad)]), "bad.yaml", "line")


def test_plugins_lists_every_group_with_its_distribution():
    res = _ok(runner.invoke(app, ["plugins"]))
    for name in ("mdi", "cyclegan", "identity", "adversarial", "triplet_divs", "image_folder"):
        assert name in res.stdout


def test_extract_writes_invariant_images(tmp_path, recipe_file):
    run = tmp_path / "run"
    _ok(runner.invoke(app, ["fit", str(recipe_file), "--out", str(run), "--quiet"]))
    images = tmp_path / "images"
    images.mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        Image.fromarray((rng.random((20, 24)) * 255).astype(np.uint8)).save(images / f"im{i}.png")
    out = tmp_path / "inv"
    res = _ok(runner.invoke(app, ["extract", "--run", str(run), "--domain", "B", "--images", str(images),
                                  "--out", str(out), "--device", "cpu"]))
    assert "wrote 2 image(s)" in res.stdout
    written = sorted(out.iterdir())
    assert [p.name for p in written] == ["im0.png", "im1.png"]
    assert Image.open(written[0]).size == (16, 16)  # the recipe's image_size
    _fails(runner.invoke(app, ["extract", "--run", str(run), "--domain", "B", "--images", str(images),
                               "--out", str(out), "--device", "cpu"]), "not empty")
    _fails(runner.invoke(app, ["extract", "--run", str(run), "--domain", "C", "--images", str(images),
                               "--out", str(tmp_path / "x"), "--device", "cpu"]), "'C'")


def test_eval_needs_a_known_task_and_a_run(tmp_path, recipe_file):
    run = tmp_path / "run"
    _ok(runner.invoke(app, ["fit", str(recipe_file), "--out", str(run), "--quiet"]))
    _fails(runner.invoke(app, ["eval", "--task", "no_such_task", "--run", str(run)]), "no_such_task", "available")
    empty = tmp_path / "empty"
    empty.mkdir()
    _fails(runner.invoke(app, ["eval", "--task", "classification", "--run", str(empty)]), "not a run directory")


def test_a_wide_results_table_prints_one_line_per_row_in_an_80_column_pipe(monkeypatch):
    import io

    from rich.console import Console

    from domadapt import cli
    from domadapt.tasks import TaskResult

    buffer = io.StringIO()
    monkeypatch.setattr(cli, "console", Console(file=buffer, width=80, color_system=None))
    columns = [f"class_{i}" for i in range(12)]
    result = TaskResult(task="t", rows={"source_only": {c: 12.5 for c in columns},
                                        "target_only": {c: 99.0 for c in columns}}, title="a wide table")
    cli._print_table(result.table())
    lines = buffer.getvalue().splitlines()
    assert any("Source only" in line and line.count("12.5") == 12 for line in lines)
    assert any("Target only" in line and line.count("99.0") == 12 for line in lines)
    assert cli.console.width == 80  # restored
