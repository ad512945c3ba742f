"""The embedded default recipe end to end through the CLI, at a tiny size: fit, the table, eval, extract."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from domadapt.cli import app

RECIPE = Path(__file__).resolve().parents[3] / "recipes" / "digits_embedded.yaml"
TINY = [
    "data.source.limit=48", "data.target.limit=48",
    "method.ngf=4", "method.nef=4", "method.ndf=4", "method.n_blocks=1", "method.invariant_blocks=2",
    "train.epochs=1", "train.decay_epochs=0", "train.batch_size=8", "train.precision=fp32",
    "task.epochs=1", "task.batch_size=16", "task.repeats=2",
]

runner = CliRunner()


def _args(*overrides):
    out = []
    for item in (*TINY, *overrides):
        out += ["--set", item]
    return out


def test_embedded_default_runs_end_to_end_through_the_cli(tmp_path):
    run = tmp_path / "run"
    res = runner.invoke(app, ["fit", str(RECIPE), "--out", str(run), "--quiet", *_args()])
    assert res.exit_code == 0, res.stdout + res.stderr
    assert "Source only" in res.stdout and "Adapted (mdi)" in res.stdout and "Target only" in res.stdout
    assert "±" in res.stdout  # two heads per protocol: mean ± std
    metrics = json.loads((run / "metrics.json").read_text())
    assert list(metrics["rows"]) == ["source_only", "adapted", "target_only"]
    for protocol, row in metrics["rows"].items():
        assert 0.0 <= row["accuracy"] <= 100.0 and row["accuracy_std"] >= 0.0
        details = metrics["details"][protocol]
        assert [h["seed"] for h in details["heads"]] == [0, 1]
        assert sum(map(sum, details["confusion_matrix"])) == 2 * details["test_size"]  # summed over the heads
    assert metrics["details"]["adapted"]["train_size"] == 48

    res = runner.invoke(app, ["eval", "--task", "classification", "--run", str(run), "--quiet"])
    assert res.exit_code == 0, res.stdout + res.stderr
    again = json.loads((run / "eval_classification.json").read_text())
    # Re-evaluation from the checkpoint reproduces the fit's table (seeded heads, same weights).
    assert again["rows"] == metrics["rows"]


def test_missing_real_mnist_is_one_clear_error_and_leaves_no_run(tmp_path):
    run = tmp_path / "run"
    res = runner.invoke(app, ["fit", str(RECIPE), "--out", str(run), "--quiet", *_args(
        f"data.source={{name: mnist, root: {tmp_path / 'nothing'}, download: false}}")])
    assert res.exit_code == 1
    assert "Traceback" not in res.stdout + res.stderr
    assert str(tmp_path / "nothing") in res.stderr
    assert not run.exists()
