"""Studies end to end on the tiny generated data: runs, skipping, resuming, conflicts, the combined table, errors."""

from __future__ import annotations

import csv
import json
import statistics
from dataclasses import dataclass

import pytest
import torch
import yaml
from typer.testing import CliRunner

from domadapt import registry
from domadapt.api import prepare_run_dir
from domadapt.cli import app
from domadapt.config import bounded
from domadapt.errors import RecipeError, RunDirError
from domadapt.study import load_study, plan_study, run_study, variant_overrides
from domadapt.tasks import Task, TaskResult
from domadapt.testing import tiny_recipe_data
from domadapt.train.trainer import Trainer

runner = CliRunner()


class _NearestMean(Task):
    """Nearest class mean on flattened pixels (raw or encoded), its class means from a seeded subset of the
    source's training images, so its accuracy moves with the seed as a real head's does."""

    @dataclass
    class Config:
        keep: int = bounded(4, min=2)
        repeats: int = bounded(1, min=1)

    def run(self, env):
        xa, ya = env.raw(env.source.load("train"))
        xb, yb = env.raw(env.target.load("test"))
        rows = {}
        for protocol, encode in (("source_only", False), ("adapted", True)):
            accs = []
            for k in range(self.config.repeats):
                idx = torch.randperm(len(xa), generator=torch.Generator().manual_seed(env.seed * 100 + k))
                fa, la = xa[idx[:self.config.keep]], ya[idx[:self.config.keep]]
                fa, fb = (env.encode(fa, "A"), env.encode(xb, "B")) if encode else (fa, xb)
                classes = la.unique()
                means = torch.stack([fa[la == c].flatten(1).mean(0) for c in classes])
                pred = classes[torch.cdist(fb.flatten(1), means).argmin(1)]
                accs.append(100.0 * (pred == yb).float().mean().item())
            rows[protocol] = {"accuracy": statistics.fmean(accs), "error": 100.0 - statistics.fmean(accs)}
            if len(accs) > 1:
                rows[protocol]["accuracy_std"] = statistics.stdev(accs)
        return TaskResult("nearest_mean", rows, title="nearest mean")


@pytest.fixture(autouse=True)
def nearest_mean_task():
    registry.register("tasks", "nearest_mean", _NearestMean, distribution="tests")
    yield
    registry.refresh(registrations=True)


def _base(tmp_path, **sections):
    data = tiny_recipe_data(method={"name": "passthrough"}, losses={}, task={"name": "nearest_mean"}, **sections)
    path = tmp_path / "recipes" / "base.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def _study(tmp_path, body, name="study.yaml"):
    path = tmp_path / "studies" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


TWO_BY_TWO = {
    "name": "tiny_table", "recipe": "../recipes/base.yaml", "seeds": [0, 1], "title": "Table T: nearest means",
    "variants": {
        "few": {"label": "Few means", "set": ["task.keep=3"]},
        "many": {"label": "Many means", "set": {"task": {"name": "nearest_mean", "keep": 10}}},
    },
}


def _ok(result):
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    return result


def _fails(result, *needles):
    assert result.exit_code == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert lines, result.stderr
    for needle in needles:
        assert needle in result.stderr, result.stderr
    return result


def test_two_variants_two_seeds_table_is_the_runs_mean_and_sample_std_and_a_rerun_skips_all(tmp_path):
    _base(tmp_path)
    study = _study(tmp_path, TWO_BY_TWO)
    out = tmp_path / "out"
    res = _ok(runner.invoke(app, ["study", str(study), "--out", str(out), "-q"]))
    assert "Table T: nearest means" in res.stdout and "Many means" in res.stdout
    summary = json.loads((out / "study.json").read_text())
    assert summary["protocols"] == ["source_only", "adapted"] and summary["metrics"] == ["accuracy", "error"]
    for v in summary["variants"]:
        metrics = [json.loads((out / v["name"] / f"seed{s}" / "metrics.json").read_text()) for s in (0, 1)]
        assert [m["rows"] for m in metrics] == [r["rows"] for r in v["runs"]]
        for protocol in ("source_only", "adapted"):
            values = [m["rows"][protocol]["accuracy"] for m in metrics]
            cell = v["table"][protocol]["accuracy"]
            assert cell["values"] == values and cell["seeds"] == [0, 1]
            assert cell["mean"] == pytest.approx(sum(values) / 2)
            assert cell["std"] == pytest.approx(abs(values[0] - values[1]) / 2 ** 0.5)  # sample std of two
    few = summary["variants"][0]["table"]["adapted"]["accuracy"]
    assert few["std"] > 0  # the seed matters, so the test above compared something
    saved = yaml.safe_load((out / "many" / "seed1" / "recipe.yaml").read_text())
    assert saved["seed"] == 1 and saved["task"]["keep"] == 10
    md = (out / "study.md").read_text()
    assert md.startswith("## Table T: nearest means")
    assert f"| Few means | Adapted | {few['mean']:.1f} ± {few['std']:.1f} |" in md
    rows = list(csv.DictReader((out / "study.csv").read_text().splitlines()))
    assert [(r["variant"], r["protocol"]) for r in rows] == [("few", "source_only"), ("few", "adapted"),
                                                             ("many", "source_only"), ("many", "adapted")]
    assert float(rows[1]["accuracy"]) == pytest.approx(few["mean"]) and rows[1]["accuracy_n"] == "2"
    # Again: every run is done, nothing is rewritten, and the table is the same.
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/seed*/metrics.json")}
    assert len(stamps) == 4
    _ok(runner.invoke(app, ["study", str(study), "--out", str(out), "-q"]))
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    again = json.loads((out / "study.json").read_text())
    assert [r["status"] for v in again["variants"] for r in v["runs"]] == ["done"] * 4
    assert again["variants"][0]["table"] == summary["variants"][0]["table"]
    res = _ok(runner.invoke(app, ["study", str(study), "--out", str(out), "--dry-run"]))
    assert res.stdout.count("done") >= 4


def test_single_seed_keeps_the_runs_own_std_and_table_selects_rows_and_columns(tmp_path):
    _base(tmp_path)
    body = dict(TWO_BY_TWO, variants={"rep": {"set": ["task.repeats=3"]}},
                table={"protocols": ["adapted"], "metrics": ["accuracy"], "decimals": 2})
    result = run_study(load_study(_study(tmp_path, body), seeds=[5]), tmp_path / "out", show_progress=False)
    row = json.loads((tmp_path / "out" / "rep" / "seed5" / "metrics.json").read_text())["rows"]["adapted"]
    cell = result.cells["rep"]["adapted"]["accuracy"]
    assert (cell["mean"], cell["std"], cell["n"]) == (row["accuracy"], row["accuracy_std"], 1)
    assert result.rows() == [("rep", None, [f"{row['accuracy']:.2f} ± {row['accuracy_std']:.2f}"])]
    assert "protocol" not in result.markdown()


def test_an_interrupted_run_is_resumed_and_a_changed_recipe_is_refused(tmp_path):
    # MDI with one constraint and two steps: something to checkpoint and resume, as cheaply as possible.
    data = tiny_recipe_data(task={"name": "nearest_mean"}, losses={"cycle": {"weight": 10.0}})
    data["train"].update(epochs=1, decay_epochs=0, steps_per_epoch=2, checkpoint_every=1, sample_every=0)
    (tmp_path / "recipes").mkdir()
    (tmp_path / "recipes" / "base.yaml").write_text(yaml.safe_dump(data))
    body = {"name": "mdi_table", "recipe": "../recipes/base.yaml", "variants": {"mdi": {}}}
    study = load_study(_study(tmp_path, body))
    out = tmp_path / "out"
    (run,) = plan_study(study, out)
    assert (run.seed, run.state) == (0, "todo")
    prepare_run_dir(run.run_dir, run.recipe)
    Trainer(run.recipe, run.run_dir, show_progress=False, stop_at_step=1).fit()  # as if interrupted at step 1
    assert [r.state for r in plan_study(study, out)] == ["resume"]
    res = _ok(runner.invoke(app, ["study", str(study.path), "--out", str(out), "--dry-run"]))
    assert "resume" in res.stdout and not (out / "study.json").exists()
    result = run_study(study, out, show_progress=False)
    assert [r.status for r in result.runs] == ["resumed"]
    log = [json.loads(line) for line in (run.run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [entry["step"] for entry in log] == [1, 2]  # continued from step 1, not restarted
    ckpt = run.run_dir / "checkpoints" / "last.pt"
    stamp = ckpt.stat().st_mtime_ns
    assert [r.status for r in run_study(study, out, show_progress=False).runs] == ["done"]
    assert ckpt.stat().st_mtime_ns == stamp
    # A run saved before an option existed, at that option's default, is the same recipe: still done.
    saved_path = run.run_dir / "recipe.yaml"
    saved = yaml.safe_load(saved_path.read_text())
    del saved["train"]["critic_steps"], saved["train"]["discriminator"]
    saved_path.write_text(yaml.safe_dump(saved, sort_keys=False))
    assert [r.status for r in run_study(study, out, show_progress=False).runs] == ["done"]
    # The same run directory for another recipe: refused before anything runs, naming the key; --force replaces.
    changed = _study(tmp_path, dict(body, variants={"mdi": {"set": ["losses.cycle.weight=3"]}}))
    with pytest.raises(RunDirError) as info:
        run_study(load_study(changed), out, show_progress=False)
    assert str(run.run_dir) in str(info.value) and "losses.cycle.weight" in str(info.value)
    assert ckpt.stat().st_mtime_ns == stamp
    _fails(runner.invoke(app, ["study", str(changed), "--out", str(out), "-q"]), "losses.cycle.weight", "--force")
    res = _ok(runner.invoke(app, ["study", str(changed), "--out", str(out), "--dry-run"]))
    assert "conflict" in res.stdout
    _ok(runner.invoke(app, ["study", str(changed), "--out", str(out), "-q", "--force"]))
    assert yaml.safe_load((run.run_dir / "recipe.yaml").read_text())["losses"]["cycle"]["weight"] == 3


def test_a_failing_variant_is_reported_and_the_others_still_run(tmp_path):
    _base(tmp_path)
    body = dict(TWO_BY_TWO, seeds=[0], variants={
        "broken": {"set": {"data.target": {"name": "image_folder", "root": str(tmp_path / "nowhere")}}},
        "fine": {}})
    out = tmp_path / "out"
    res = _fails(runner.invoke(app, ["study", str(_study(tmp_path, body)), "--out", str(out), "-q"]),
                 "broken", "nowhere")
    assert "fine" in res.stdout
    summary = json.loads((out / "study.json").read_text())
    broken, fine = summary["variants"]
    assert broken["runs"][0]["status"] == "failed" and "nowhere" in broken["runs"][0]["error"]
    assert broken["table"] == {} and fine["table"]["adapted"]["accuracy"]["n"] == 1
    assert "| broken (0/1 seeds) | Source only | - | - |" in (out / "study.md").read_text()
    # --only runs one variant; the table still shows every finished run.
    _ok(runner.invoke(app, ["study", str(_study(tmp_path, body)), "--out", str(out), "-q", "--only", "fine"]))
    _fails(runner.invoke(app, ["study", str(_study(tmp_path, body)), "--out", str(out), "--only", "fien"]),
           "'fien'", "broken, fine")


def test_mapping_overrides_replace_whole_values(tmp_path):
    assert variant_overrides({"losses": {}, "method": {"name": "passthrough"}, "train.lr": 2e-4}) == [
        "losses={}", "method={name: passthrough}", "train.lr=0.0002"]
    path = tmp_path / "recipes" / "base.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump(tiny_recipe_data(task={"name": "nearest_mean"})))  # MDI with five losses
    body = {"name": "s", "recipe": "../recipes/base.yaml", "set": ["train.epochs=1", "train.decay_epochs=0"],
            "variants": {"raw": {"set": {"method": {"name": "passthrough"}, "losses": {}}}, "mdi": {}}}
    study = load_study(_study(tmp_path, body))
    raw, mdi = (v.recipes[0] for v in study.variants)
    assert (raw.method.name, raw.losses, raw.train.epochs) == ("passthrough", [], 1)
    assert (mdi.method.name, len(mdi.losses), mdi.method.config.ngf, mdi.train.epochs) == ("mdi", 5, 4, 1)


@pytest.mark.parametrize("change, needles", [
    ({"variantz": {}}, ["study.yaml", "variantz", "accepted keys"]),
    ({"recipe": "../recipes/missing.yaml"}, ["study.yaml", "recipe", "missing.yaml", "does not exist"]),
    ({"variants": {}}, ["study.yaml", "variants", "no variants"]),
    ({"variants": {"a": {"label": "Same"}, "b": {"label": "Same"}}}, ["variants.b.label", "'Same'", "'a'"]),
    ({"seeds": "0,1"}, ["seeds", "a list of int"]),
    ({"seeds": [0, 0]}, ["seeds", "twice"]),
    ({"variants": {"a/b": {}}}, ["variants.a/b", "folder name"]),
    ({"variants": {"a": {"set": ["train.epohcs=3"]}}}, ["base.yaml", "variant a", "train.epohcs", "accepted keys"]),
    ({"variants": {"a": {"set": "task.keep=3"}}}, ["variants.a.set", "a list of str or a mapping"]),
    ({"variants": {"a": {"set": ["task.keep"]}}}, ["variants.a.set", "key.path=value"]),
    ({"variants": {"a": {"set": {"task": None}}}}, ["variants.a.set", "no task"]),
])
def test_bad_study_files_name_the_file_and_key_path(tmp_path, change, needles):
    _base(tmp_path)
    path = _study(tmp_path, {**TWO_BY_TWO, **change})
    with pytest.raises(RecipeError) as info:
        load_study(path)
    for needle in needles:
        assert needle in str(info.value), str(info.value)
    res = _fails(runner.invoke(app, ["study", str(path), "--dry-run"]), *needles)
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_folder_holding_another_study_is_not_written_over(tmp_path):
    _base(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "study.json").write_text(json.dumps({"name": "someone_else"}))
    _fails(runner.invoke(app, ["study", str(_study(tmp_path, TWO_BY_TWO)), "--out", str(out), "-q"]),
           "'someone_else'", "--force")
    assert not (out / "few").exists()


def test_a_variant_marked_not_default_runs_only_when_named(tmp_path):
    _base(tmp_path)
    body = dict(TWO_BY_TWO, seeds=[0], variants={
        "cpu": {"label": "CPU schedule"},
        "gpu": {"label": "GPU schedule", "set": ["task.keep=10"], "default": False}})
    path, out = _study(tmp_path, body), tmp_path / "out"
    listed = _ok(runner.invoke(app, ["study", str(path), "--out", str(out), "--dry-run"]))
    assert "not run by" in listed.stdout and "todo" in listed.stdout  # the gpu row (wrapped), the cpu row
    _ok(runner.invoke(app, ["study", str(path), "--out", str(out), "-q"]))
    assert (out / "cpu" / "seed0" / "metrics.json").is_file() and not (out / "gpu").exists()
    table = (out / "study.md").read_text()
    assert "CPU schedule" in table and "GPU schedule" not in table  # no empty row for a variant never run
    assert "not run (default: false, run with --only): gpu" in table
    _ok(runner.invoke(app, ["study", str(path), "--out", str(out), "-q", "--only", "gpu"]))
    assert (out / "gpu" / "seed0" / "metrics.json").is_file()
    table = (out / "study.md").read_text()
    assert "GPU schedule" in table and "not run (default" not in table


# ------------------------------------------------------------------------------------------------ --jobs


SEG_SCENES = {"name": "synthetic_driving", "size": [32, 48], "train": 8, "val": 2, "test": 4}


def _segmentation_base(tmp_path):
    """A recipe of the installed segmentation plugin (worker processes see installed plugins only)."""
    data = {"name": "seg", "seed": 0,
            "data": {"source": {**SEG_SCENES, "modality": "rgb"}, "target": {**SEG_SCENES, "modality": "thermal"},
                     "image_size": [32, 32], "load_size": [32, 48], "channels": 3},
            "method": {"name": "passthrough"}, "losses": {}, "train": {"device": "cpu", "epochs": 1,
                                                                       "decay_epochs": 0},
            "task": {"name": "segmentation", "epochs": 2, "batch_size": 4, "overlays": 0, "val_fraction": 0.25,
                     "protocols": ["source_only", "target_only"], "test_splits": ["test"]}}
    path = tmp_path / "recipes" / "seg.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def test_jobs_run_in_worker_processes_with_the_same_table(tmp_path):
    """--jobs 2: each run in its own process with half the cores; the same rows as one at a time (up to the float
    rounding of another thread count), each run's log lines reported under its name, and a rerun skips all."""
    from domadapt.study import threads_per_job

    assert threads_per_job(2, cores=2) == 1 and threads_per_job(3, cores=8) == 2 and threads_per_job(4, cores=2) == 1
    _segmentation_base(tmp_path)
    body = {"name": "seg_jobs", "recipe": "../recipes/seg.yaml", "seeds": [0, 1],
            "variants": {"baselines": {"label": "Baselines"}}}
    study = _study(tmp_path, body)
    res = _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "par"), "-q", "--jobs", "2"]))
    assert "2 runs at a time, " in res.stderr + res.stdout
    said = res.stderr + res.stdout
    assert "baselines seed 1: mfnet head (source_only): best held-out" in " ".join(said.split())
    assert "baselines seed 0: mfnet head (target_only): best held-out" in " ".join(said.split())
    _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "seq"), "-q"]))
    par, seq = (json.loads((tmp_path / d / "study.json").read_text()) for d in ("par", "seq"))
    for a, b in zip(par["variants"][0]["runs"], seq["variants"][0]["runs"]):
        assert a["status"] == b["status"] == "ran"
        for protocol, row in b["rows"].items():
            for key, value in row.items():
                if isinstance(value, (int, float)):
                    assert a["rows"][protocol][key] == pytest.approx(value, abs=0.5), (protocol, key)
    again = _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "par"), "-q", "--jobs", "2"]))
    assert "done" in again.stderr + again.stdout
    assert [r["status"] for r in json.loads((tmp_path / "par" / "study.json").read_text())["variants"][0]["runs"]] \
        == ["done", "done"]


def test_jobs_say_what_each_run_is_doing_as_it_goes(tmp_path):
    """In worker processes there are no bars: each run's training says each tenth of its steps, its task each
    quarter of a head's steps, as lines under the run's name, before the run's end line."""
    _segmentation_base(tmp_path)
    tiny = {"name": "cyclegan", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 1}
    body = {"name": "seg_jobs_lines", "recipe": "../recipes/seg.yaml", "seeds": [0, 1],
            "variants": {"cg": {"set": {"method": tiny, "losses": {"adversarial": {}, "cycle": {"weight": 10.0}},
                                        "train.batch_size": 2, "task.protocols": ["adapted"]}}}}
    res = _ok(runner.invoke(app, ["study", str(_study(tmp_path, body)), "--out", str(tmp_path / "o"), "-q",
                                  "--jobs", "2"]))
    lines = [" ".join(line.split()) for line in (res.stdout + res.stderr).splitlines()]
    for seed in (0, 1):
        mine = [line for line in lines if line.startswith(f"cg seed {seed}: ")]
        steps = [line for line in mine if ": training steps: " in line]
        assert steps and steps[-1].endswith("4 of 4"), mine          # 8 scenes, batch 2, one epoch
        head = [line for line in mine if ": mfnet head (adapted): " in line and " of " in line]
        assert any(line.endswith("2 of 2") for line in head), mine
        assert mine[-1].startswith(f"cg seed {seed}: ran in ")
        assert mine.index(steps[-1]) < mine.index(head[0])


def test_a_failing_run_among_jobs_fails_alone(tmp_path):
    _segmentation_base(tmp_path)
    body = {"name": "seg_jobs_fail", "recipe": "../recipes/seg.yaml", "seeds": [0],
            "variants": {"good": {}, "bad": {"set": {"task.val_fraction": 0.5, "task.batch_size": 8}}}}
    study = _study(tmp_path, body)
    res = _fails(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "o"), "-q", "--jobs", "2"]),
                 "bad seed 0")
    assert "fewer than task.batch_size 8" in res.stderr
    runs = {v["name"]: v["runs"][0]["status"] for v in json.loads((tmp_path / "o" / "study.json").read_text())
            ["variants"]}
    assert runs == {"good": "ran", "bad": "failed"}


# ------------------------------------------------------------------------------------- the submitit launcher


def test_the_submitit_launcher_runs_each_run_as_a_job_and_resumes_a_requeued_one(tmp_path):
    """--launcher submitit --cluster local: every run a job (submitit's local executor: processes on this machine,
    as Slurm jobs would be); the table as the local launcher's; a run left interrupted is resumed when it is
    submitted again (a checkpoint and no result: its job resumes it), and a second submission skips the finished
    runs."""
    pytest.importorskip("submitit")
    _segmentation_base(tmp_path)
    body = {"name": "seg_submitit", "recipe": "../recipes/seg.yaml", "seeds": [0, 1],
            "variants": {"baselines": {"label": "Baselines"}}}
    study = _study(tmp_path, body)
    res = _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "o"), "-q", "--launcher", "submitit",
                                  "--cluster", "local", "--launcher-set", "timeout_min=10",
                                  "--launcher-set", "cpus_per_task=1"]))
    said = " ".join((res.stdout + res.stderr).split())
    assert "baselines seed 0: job " in said and "baselines seed 1: ran in" in said
    assert list((tmp_path / "o" / "jobs").iterdir())                       # the jobs' logs
    _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "seq"), "-q"]))
    par, seq = (json.loads((tmp_path / d / "study.json").read_text()) for d in ("o", "seq"))
    for a, b in zip(par["variants"][0]["runs"], seq["variants"][0]["runs"]):
        assert a["status"] == "ran" and a["rows"].keys() == b["rows"].keys()
        for protocol, row in b["rows"].items():
            assert a["rows"][protocol]["mIoU"] == pytest.approx(row["mIoU"], abs=0.5)
    # A job the scheduler requeues finds its run interrupted (a checkpoint, no result) and resumes it.
    from domadapt.recipe import dump_recipe
    from domadapt.study.launchers import _StudyJob

    run = plan_study(load_study(study), tmp_path / "o")[0]
    (run.run_dir / "metrics.json").unlink()
    (run.run_dir / "checkpoints").mkdir(exist_ok=True)
    torch.save({"step": 0}, run.run_dir / "checkpoints" / "last.pt")
    assert plan_study(load_study(study), tmp_path / "o")[0].state == "resume"
    job = _StudyJob(dump_recipe(run.recipe), str(run.run_dir / "recipe.yaml"), str(run.run_dir), False, 1)
    assert job.checkpoint().function is job                     # requeued as itself
    again = _ok(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "o"), "-q", "--launcher",
                                    "submitit", "--cluster", "debug"]))
    statuses = [r["status"] for r in json.loads((tmp_path / "o" / "study.json").read_text())["variants"][0]["runs"]]
    assert statuses == ["resumed", "done"], (statuses, again.stdout)


def test_launcher_options_are_checked_in_one_line(tmp_path):
    _segmentation_base(tmp_path)
    study = _study(tmp_path, {"name": "s", "recipe": "../recipes/seg.yaml", "variants": {"v": {}}})
    _fails(runner.invoke(app, ["study", str(study), "--launcher", "condor"]), "--launcher 'condor'")
    _fails(runner.invoke(app, ["study", str(study), "--cluster", "slurm"]), "apply to --launcher submitit only")
    _fails(runner.invoke(app, ["study", str(study), "--launcher", "submitit", "--launcher-set", "timeout_min"]),
           "expected KEY=VALUE")
    pytest.importorskip("submitit")
    _fails(runner.invoke(app, ["study", str(study), "--out", str(tmp_path / "o"), "--launcher", "submitit",
                               "--cluster", "pbs"]), "--cluster 'pbs' is not one of slurm, local, debug")
    assert not (tmp_path / "o").exists()
