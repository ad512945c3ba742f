"""benchmarks/digits_diagnosis.py reads finished runs as they were scored, at a tiny size: the scored accuracy it
recomputes equals metrics.json, and the original run directory is left as it was."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from domadapt import api
from domadapt.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[3]
RECIPE = ROOT / "recipes" / "digits_embedded.yaml"
TINY = ["method={name: passthrough}", "losses={}", "data.source.limit=48", "data.target.limit=48",
        "task.net=lenet", "task.epochs=1", "task.batch_size=16", "task.repeats=1", "train.precision=fp32"]


def _fit(run_dir: Path, *overrides: str) -> dict:
    api.fit(load_recipe(RECIPE, [*TINY, *overrides]), run_dir, show_progress=False, log=lambda *a, **k: None)
    return json.loads((run_dir / "metrics.json").read_text())


def _diagnose(*runs: Path) -> list[dict]:
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "digits_diagnosis.py"), "--judge-epochs", "1",
                           *map(str, runs)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("cpu: ")
    return [json.loads(line) for line in lines[1:]]


@pytest.mark.parametrize("protocol", ["head_adaptation", "source_only"])
def test_the_diagnosis_recomputes_the_scored_accuracy_and_leaves_the_run_alone(tmp_path, protocol):
    extra = ["task.adaptation=[{name: sbadagan, ngf: 4, n_blocks: 1, ndf: 4, noise_dim: 4}]"] \
        if protocol == "head_adaptation" else []
    run = tmp_path / protocol
    metrics = _fit(run, f"task.protocols=[{protocol}]", *extra)
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
    [out] = _diagnose(run)
    row = next(iter(metrics["rows"]))
    assert out["row"] == row and out["scored"] == out["measured"] == round(metrics["rows"][row]["accuracy"], 1)
    for split in ("target_test", "source_test"):
        assert set(out["batchnorm"][split]) == {"trained", "target_stats", "source_stats"}
    if protocol == "head_adaptation":
        # The method's source predictor, the translators judged, and SBADA-GAN's classifiers alone.
        assert out["source_predictor_on_source_test"] == \
            round(metrics["details"][row]["source_test_accuracy"], 1)
        assert set(out["translation"]["G_st_map"]) == {str(c) for c in range(10)}
        assert set(out["parts"]["target_test"]) == {"C_t(x)", "C_s(G_ts(x))", "C_s(x)", "C_t(G_st(x))"}
    else:
        assert "translation" not in out and "source_predictor_on_source_test" not in out
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*")} == before  # nothing in the run was written
