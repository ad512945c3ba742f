"""Re-evaluating a run with other task or data options (``eval_recipe``, ``evaluate``, ``domadapt eval --set
--out``), and ``Task.check_data`` stopping ``fit`` before a run directory exists.

The run is the passthrough method on the generated shapes (nothing to train), with a probe task registered here whose
one metric is a known function of its options and of the data: the mean of the prepared target images times
``scale``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

import pytest
import torch
import yaml
from typer.testing import CliRunner

from domadapt import registry
from domadapt.api import eval_recipe, evaluate, fit
from domadapt.cli import app
from domadapt.config import bounded
from domadapt.errors import DataError, DomadaptError, PluginError, RecipeError
from domadapt.hardware import cpu_info
from domadapt.recipe import parse_recipe
from domadapt.tasks import Task, TaskResult
from domadapt.testing import SyntheticShapes, tiny_recipe_data
from domadapt.train.precision import resolve_precision

runner = CliRunner()


class ProbeTask(Task):
    """Reports ``scale`` x the mean of the prepared ``split`` target images, their count and their size."""

    @dataclass
    class Config:
        scale: float = bounded(1.0, min=0.0)
        split: Literal["train", "test"] = "test"

    def run(self, env):
        ds = env.target.load(self.config.split)
        feats = [chunk for chunk in env.encoded(ds, "B", batch_size=5)]
        total = sum(float(c.double().sum()) for c in feats)
        mean = total / sum(c.numel() for c in feats)
        if env.run_dir is not None:
            (env.run_dir / "probe.txt").write_text(f"{mean}\n")
        return TaskResult("probe", {"adapted": {"mean": mean * self.config.scale, "count": float(len(ds))}},
                          details={"scale": self.config.scale, "hw": list(feats[0].shape[-2:])})


class PickyTask(ProbeTask):
    """A task whose data check fails: as a place-recognition task would on a pass without positions."""

    checked: list = []

    def check_data(self, source, target, domains=None):
        PickyTask.checked.append((source, target))
        raise DataError("route/poses.csv: frame_0007.png has no position")


@pytest.fixture(autouse=True)
def tasks(monkeypatch):
    monkeypatch.delenv(registry.AUTOLOAD_ENV, raising=False)
    registry.refresh()
    registry.register("tasks", "probe", ProbeTask)
    registry.register("tasks", "probe_other", ProbeTask)
    registry.register("tasks", "picky", PickyTask)
    yield
    registry.refresh(registrations=True)


def identity_recipe(**task):
    return tiny_recipe_data(method={"name": "passthrough"}, losses={}, task={"name": "probe", **task})


@pytest.fixture
def run(tmp_path):
    result = fit(parse_recipe(identity_recipe(scale=2.0)), tmp_path / "run", show_progress=False, log=lambda m: None)
    assert result.task.rows["adapted"]["count"] == 12.0
    return result.run_dir


def fitted_mean(run) -> float:
    """The unscaled mean the fit's task saw (its table holds scale 2 x mean)."""
    return json.loads((run / "metrics.json").read_text())["rows"]["adapted"]["mean"] / 2.0


# --------------------------------------------------------------------------------------------- eval_recipe


def test_eval_recipe_keeps_the_runs_task_options_and_applies_overrides(run):
    assert eval_recipe(run).task.config.scale == 2.0
    assert eval_recipe(run, "probe").task.config.scale == 2.0  # the same task: its saved options
    assert eval_recipe(run, "probe_other").task.config.scale == 1.0  # another task: its defaults
    r = eval_recipe(run, overrides=["task.scale=3", "task.split=train", "data.target.count=5"])
    assert r.task.name == "probe" and r.task.config.scale == 3.0 and r.task.config.split == "train"
    assert r.target.config.count == 5
    assert r.method.name == "passthrough" and r.seed == 0  # everything else as the run saved it
    other = eval_recipe(run, "probe_other", overrides=["task.scale=0.5"])
    assert other.task.name == "probe_other" and other.task.config.scale == 0.5


@pytest.mark.parametrize("override, key", [
    ("method.ngf=8", "method.ngf"),
    ("method={name: mdi}", "method"),
    ("losses.cycle.weight=1", "losses.cycle.weight"),
    ("train.epochs=3", "train.epochs"),
    ("seed=1", "seed"),
])
def test_eval_refuses_to_change_what_was_trained(run, override, key):
    with pytest.raises(RecipeError, match=r"eval can change only task\.\* and data\.\*") as info:
        eval_recipe(run, overrides=["task.scale=3", override])
    assert info.value.key_path == key and override in str(info.value)
    with pytest.raises(RecipeError, match="eval can change only"):
        evaluate(run, device="cpu", overrides=[override])
    assert not (run / "eval_probe.json").exists()


def test_a_bad_task_override_names_its_key(run):
    with pytest.raises(RecipeError, match="accepted keys: scale, split") as info:
        eval_recipe(run, overrides=["task.nope=1"])
    assert info.value.key_path == "task.nope"
    with pytest.raises(RecipeError, match="'val'") as info:
        eval_recipe(run, overrides=["task.split=val"])
    assert info.value.key_path == "task.split"


# --------------------------------------------------------------------------------------------- evaluate


def test_evaluate_runs_the_overridden_task_and_writes_out(run, tmp_path):
    mean = fitted_mean(run)
    out = tmp_path / "elsewhere" / "probe_x3.json"
    result = evaluate(run, device="cpu", overrides=["task.scale=3"], out=out, log=lambda m: None)
    assert result.rows["adapted"]["mean"] == pytest.approx(3.0 * mean, rel=1e-12)
    saved = json.loads(out.read_text())
    assert saved["overrides"] == ["task.scale=3"] and saved["details"]["scale"] == 3.0
    assert saved["rows"]["adapted"]["mean"] == pytest.approx(3.0 * mean, rel=1e-12)
    assert float((tmp_path / "elsewhere" / "probe_x3" / "probe.txt").read_text()) == pytest.approx(mean)
    assert not (run / "eval_probe.json").exists()  # only where it was asked
    # A data override reaches the task: another pass, another size.
    other = evaluate(run, device="cpu", overrides=["data.target.count=5", "data.image_size=8"],
                     out=tmp_path / "small.json", log=lambda m: None)
    assert other.rows["adapted"]["count"] == 5.0 and other.details["hw"] == [8, 8]
    # Without overrides, the run's own numbers come back, in RUN/eval_<task>.json.
    again = evaluate(run, device="cpu", log=lambda m: None)
    assert again.rows["adapted"]["mean"] == pytest.approx(2.0 * mean, rel=1e-12)
    assert json.loads((run / "eval_probe.json").read_text())["overrides"] == []


def test_an_out_without_a_suffix_is_written_or_refused_before_the_task_runs(run, tmp_path):
    out = tmp_path / "results"
    try:
        evaluate(run, device="cpu", out=out, log=lambda m: None)
    except DomadaptError:
        assert not out.exists() and not list(tmp_path.glob(".results*"))  # refused before any work
    else:
        assert json.loads(out.read_text())["overrides"] == []


# --------------------------------------------------------------------------------------------- the CLI


def test_cli_eval_with_set_and_out(run, tmp_path):
    mean = fitted_mean(run)
    out = tmp_path / "e.json"
    res = runner.invoke(app, ["eval", "--task", "probe", "--run", str(run), "--set", "task.scale=3",
                              "--set", "data.target.count=5", "--out", str(out), "--device", "cpu", "--quiet"])
    assert res.exit_code == 0, res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr and res.stderr == ""
    assert "written" in res.stdout and str(out) in res.stdout.replace("\n", "")  # rich folds a long path
    saved = json.loads(out.read_text())
    assert saved["overrides"] == ["task.scale=3", "data.target.count=5"]
    assert saved["rows"]["adapted"]["count"] == 5.0 and saved["details"]["scale"] == 3.0
    five = SyntheticShapes(SyntheticShapes.Config(domain="B", size=16, count=5)).load("test")
    expected = float((five.all()[0] * 2 - 1).double().mean())  # identity: the prepared images themselves
    assert saved["rows"]["adapted"]["mean"] == pytest.approx(3.0 * expected, rel=1e-6)
    assert mean != pytest.approx(expected)  # the override did change the pass


@pytest.mark.parametrize("override, needles", [
    ("task.nope=1", ("task.nope", "accepted keys")),
    ("method.ngf=8", ("method.ngf", "eval can change only")),
])
def test_cli_eval_bad_set_is_one_line_and_exit_1(run, tmp_path, override, needles):
    out = tmp_path / "e.json"
    res = runner.invoke(app, ["eval", "--task", "probe", "--run", str(run), "--set", override, "--out", str(out),
                              "--device", "cpu", "--quiet"])
    assert res.exit_code == 1, res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert all(n in lines[0] for n in needles), lines[0]
    assert not out.exists()


# --------------------------------------------------------------------------------------------- check_data


def test_check_data_failing_in_fit_leaves_no_run_directory(tmp_path):
    PickyTask.checked.clear()
    data = tiny_recipe_data(task={"name": "picky"})  # an MDI recipe: it would train first (one step, were the
    data["train"].update(epochs=1, decay_epochs=0, steps_per_epoch=1)  # check ever skipped)
    recipe = parse_recipe(data)
    with pytest.raises(DataError, match="frame_0007.png has no position"):
        fit(recipe, tmp_path / "run", show_progress=False)
    assert not (tmp_path / "run").exists()
    ((source, target),) = PickyTask.checked  # called once, with the recipe's two datasets
    assert isinstance(source, SyntheticShapes) and isinstance(target, SyntheticShapes)
    assert (source.config.domain, target.config.domain) == ("A", "B")
    # Through the CLI: one line, exit 1, still no directory.
    recipe_file = tmp_path / "picky.yaml"
    recipe_file.write_text(yaml.safe_dump(data))
    res = runner.invoke(app, ["fit", str(recipe_file), "--out", str(tmp_path / "run"), "--quiet"])
    assert res.exit_code == 1 and "frame_0007.png has no position" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


class OldSignatureTask(ProbeTask):
    def check_data(self, source, target):  # the hook's earlier form, without domains
        pass


def test_a_check_data_without_domains_is_named_as_the_plugins_error(tmp_path):
    registry.register("tasks", "old_signature", OldSignatureTask)
    data = tiny_recipe_data(method={"name": "passthrough"}, losses={}, task={"name": "old_signature"})
    with pytest.raises(PluginError, match=r"task 'old_signature': check_data must take \(source, target, domains"):
        fit(parse_recipe(data), tmp_path / "run", show_progress=False)
    assert not (tmp_path / "run").exists()


def test_check_data_failing_never_touches_an_existing_run(run):
    before = sorted(p.name for p in run.iterdir())
    metrics = (run / "metrics.json").read_text()
    with pytest.raises(DataError):
        fit(parse_recipe(tiny_recipe_data(method={"name": "passthrough"}, losses={}, task={"name": "picky"})), run,
            force=True, show_progress=False)
    assert sorted(p.name for p in run.iterdir()) == before and (run / "metrics.json").read_text() == metrics


def test_eval_says_the_device_and_precision_it_scores_in(run):
    lines: list[str] = []
    evaluate(run, device="cpu", log=lines.append)
    chosen = resolve_precision(eval_recipe(run).train.precision, torch.device("cpu"))
    assert lines[0] == f"cpu ({cpu_info().model}, {cpu_info().kind}): {chosen.describe()}"
