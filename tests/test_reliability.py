"""No lost work: kill -9, SIGINT / SIGTERM, a failing disk, a corrupted checkpoint, a run too big for memory, a
changed schedule on resume, per-process state under DDP. Runs that need a process of their own are launched with
``python -m domadapt`` (one thread each)."""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from typer.testing import CliRunner

from domadapt.api import fit, prepare_run_dir
from domadapt.cli import app
from domadapt.errors import CheckpointError, ResourceError
from domadapt.recipe import parse_recipe
from domadapt.testing import ddp_fit_command, tiny_recipe_data
from domadapt.train import checkpoint as ckpt
from domadapt.train.checkpoint import load_checkpoint, previous_path, save_checkpoint
from domadapt.train.memory import check_memory, estimate_step_memory
from domadapt.losses.pool import ImagePool
from domadapt.train.trainer import Trainer, load_method

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _recipe(**train) -> dict:
    data = tiny_recipe_data()
    data["train"] = {**data["train"], "threads": 1, **train}
    return data


def _write(tmp_path: Path, data: dict, name: str = "r.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _fit_cmd(recipe_file: Path, run: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "domadapt", "fit", str(recipe_file), "--out", str(run), "--quiet", *extra]


def _train(run: Path, data: dict, **kw) -> Trainer:
    recipe = parse_recipe(data)
    if not kw.get("resume"):
        prepare_run_dir(run, recipe)
    trainer = Trainer(recipe, run, show_progress=False, **kw)
    trainer.fit()
    return trainer


def _differences(a, b, path: str = "") -> list[str]:
    """Paths at which two checkpoint states differ (tensors compared exactly)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k} (only one side)" for k in set(a) ^ set(b)]
        for k in set(a) & set(b):
            out += _differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{path} (length {len(a)} vs {len(b)})"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{path}[{i}]")]
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return [] if a.shape == b.shape and a.dtype == b.dtype and torch.equal(a, b) else [path]
    return [] if a == b else [f"{path} ({a!r} vs {b!r})"]


def _wait_for(predicate, timeout: float = 120.0, proc: subprocess.Popen | None = None) -> None:
    t0 = time.monotonic()
    while not predicate():
        if proc is not None and proc.poll() is not None:
            return
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.02)


def _records(run: Path) -> list[dict]:
    path = run / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


# ------------------------------------------------------------------------------------------------ kill -9


def test_kill_9_at_random_moments_then_resume_equals_the_uninterrupted_run(tmp_path, capsys):
    data = _recipe(epochs=4, decay_epochs=2, checkpoint_every=2, log_every=1, sample_every=0)
    recipe_file = _write(tmp_path, data)
    full = tmp_path / "full"
    assert subprocess.run(_fit_cmd(recipe_file, full), env=ENV, capture_output=True).returncode == 0

    run = tmp_path / "killed"
    rng = random.Random(11)
    kills, args, done = 0, [], False
    for _ in range(6):
        proc = subprocess.Popen(_fit_cmd(recipe_file, run, *args), env=ENV, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        before = len(_records(run))
        # Kill once training is under way (a record written since this start), at a random moment after that.
        _wait_for(lambda: len(_records(run)) > before and (run / "checkpoints" / "last.pt").exists(), proc=proc)
        time.sleep(rng.uniform(0.0, 0.4))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills, args = kills + 1, ["--resume"]
            continue
        _, err = proc.communicate()
        assert proc.returncode == 0, err[-2000:]
        done = True
        break
    if not done:
        res = subprocess.run(_fit_cmd(recipe_file, run, "--resume"), env=ENV, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr[-2000:]
    assert kills >= 2, "the run ended before it could be killed twice"
    with capsys.disabled():
        print(f"\nkill -9: {kills} kill(s) at random moments, each resumed")
    a = load_checkpoint(full / "checkpoints" / "last.pt")
    b = load_checkpoint(run / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 4 * 6 and b["finished"]
    # Every weight, optimiser moment, scheduler and scaler state, image pool with its generator, and the torch,
    # NumPy and Python RNG states are equal: nothing that a later step reads differs.
    assert _differences(a, b) == [], f"after {kills} kill(s)"


# ------------------------------------------------------------------------------------------ SIGINT, SIGTERM


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_writes_a_checkpoint_exits_non_zero_and_resume_continues(tmp_path, sig):
    data = _recipe(epochs=6, decay_epochs=2, checkpoint_every=1000, log_every=1, sample_every=0)
    recipe_file = _write(tmp_path, data)
    run = tmp_path / "run"
    proc = subprocess.Popen(_fit_cmd(recipe_file, run), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    _wait_for(lambda: len(_records(run)) >= 1, proc=proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, (proc.returncode, err[-2000:])
    name = signal.Signals(sig).name
    assert f"stopped by {name} after step" in err and "Traceback" not in err
    stopped = int(err.split("after step ")[1].split()[0])
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["step"] == stopped and not state["finished"]
    # No regular checkpoint falls before step 6 (the first epoch end): this one was written on the way out.
    assert stopped < 36
    res = subprocess.run(_fit_cmd(recipe_file, run, "--resume"), env=ENV, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    steps = [r["step"] for r in _records(run)]
    assert steps[-1] == 36 and sorted(set(steps)) == list(range(1, 37))


# ------------------------------------------------------------------------------------------- failing disk


def _full_disk(monkeypatch, after_bytes: int = 100):
    """``torch.save`` writes ``after_bytes`` bytes, then fails as a full disk does."""
    real = torch.save

    def failing(obj, fh, *a, **k):
        import io
        buf = io.BytesIO()
        real(obj, buf, *a, **k)
        fh.write(buf.getvalue()[:after_bytes])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(ckpt.torch, "save", failing)


def test_a_full_disk_keeps_the_previous_checkpoint_and_says_so_in_one_line(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "checkpoints" / "last.pt", {"step": 3, "w": torch.ones(3)})
    before = path.read_bytes()
    _full_disk(monkeypatch)
    with pytest.raises(CheckpointError) as info:
        save_checkpoint(path, {"step": 4, "w": torch.zeros(3)})
    msg = str(info.value)
    assert "No space left on device" in msg and "intact" in msg and "\n" not in msg
    assert path.read_bytes() == before and load_checkpoint(path)["step"] == 3
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]  # no temporary file left


def test_a_full_disk_during_training_stops_with_one_line_and_resume_uses_the_last_good_checkpoint(tmp_path,
                                                                                                 monkeypatch):
    data = _recipe(epochs=2, decay_epochs=1, checkpoint_every=2)
    run = tmp_path / "run"
    prepare_run_dir(run, parse_recipe(data))
    calls = {"n": 0}
    real_save = Trainer.save

    def save_then_fill_the_disk(self, step, finished=False):
        calls["n"] += 1
        if calls["n"] == 2:
            _full_disk(monkeypatch)
        real_save(self, step, finished)

    monkeypatch.setattr(Trainer, "save", save_then_fill_the_disk)
    with pytest.raises(CheckpointError, match="No space left on device"):
        Trainer(parse_recipe(data), run, show_progress=False).fit()
    monkeypatch.undo()
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 2
    _train(run, data, resume=True)
    full = tmp_path / "full"
    _train(full, data)
    a, b = load_checkpoint(full / "checkpoints" / "last.pt"), load_checkpoint(run / "checkpoints" / "last.pt")
    assert _differences(a["method"], b["method"]) == []


# ------------------------------------------------------------------------------- truncated or corrupted last.pt


def test_each_checkpoint_keeps_the_one_before_it(tmp_path):
    path = tmp_path / "last.pt"
    for step in (1, 2, 3):
        save_checkpoint(path, {"step": step})
    assert load_checkpoint(path)["step"] == 3
    assert load_checkpoint(previous_path(path))["step"] == 2


@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_a_corrupted_last_checkpoint_is_named_and_resume_falls_back_to_the_previous(tmp_path, damage):
    data = _recipe(epochs=2, decay_epochs=1, checkpoint_every=2)
    run = tmp_path / "run"
    _train(run, data, stop_at_step=9)  # checkpoints at 2, 4, 6 (epoch end), 8: last 8, previous 6
    last = run / "checkpoints" / "last.pt"
    assert load_checkpoint(previous_path(last))["step"] == 6
    raw = last.read_bytes()
    last.write_bytes(raw[: len(raw) // 3] if damage == "truncate" else os.urandom(len(raw)))
    with pytest.raises(CheckpointError) as info:
        load_method(parse_recipe(data), run)
    assert "last.pt" in str(info.value) and "corrupted" in str(info.value) and "\n" not in str(info.value)
    notes: list[str] = []
    _train(run, data, resume=True, log=notes.append)
    assert any("resuming from the previous checkpoint" in n and "step 6" in n for n in notes), notes
    assert (run / "checkpoints" / "last.pt.bad").exists()
    full = tmp_path / "full"
    _train(full, data)
    a, b = load_checkpoint(full / "checkpoints" / "last.pt"), load_checkpoint(last)
    assert _differences(a["method"], b["method"]) == [] and _differences(a["opt_g"], b["opt_g"]) == []


def test_an_unsafe_checkpoint_is_refused_in_domadapts_words(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("true",))

    torch.save({"format": 1, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(tmp_path / "evil.pt")
    msg = str(info.value)
    assert "holds more than weights" in msg and "not loaded" in msg
    assert "weights_only" not in msg and "PyTorch" not in msg


# ------------------------------------------------------------------------------------------------ memory


def test_a_run_that_cannot_fit_in_memory_is_refused_before_its_run_directory(tmp_path):
    recipe_file = _write(tmp_path, _recipe(), "tiny.yaml")
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["fit", str(recipe_file), "--out", str(run), "--set", "data.image_size=60000",
                                   "--set", "data.load_size=60000"])
    assert res.exit_code == 1
    assert "one training step needs about" in res.output and "TiB" in res.output and "--force-memory" in res.output
    assert "Traceback" not in res.output and not run.exists()


def test_force_memory_runs_anyway_and_the_check_is_skipped(tmp_path, monkeypatch):
    from domadapt.train import memory
    monkeypatch.setattr(memory, "available_memory", lambda device: (1024, "available host memory"))
    data = _recipe(epochs=1, decay_epochs=0)
    with pytest.raises(ResourceError, match="1.0 KiB is available host memory"):
        fit(parse_recipe(data), tmp_path / "refused", show_progress=False)
    assert not (tmp_path / "refused").exists()
    result = fit(parse_recipe(data), tmp_path / "forced", show_progress=False, force_memory=True)
    assert (result.run_dir / "checkpoints" / "last.pt").exists()


def test_the_estimate_scales_with_the_image_and_the_batch_and_leaves_the_rng_alone():
    def est(size: int, batch: int):
        data = _recipe(batch_size=batch)
        data["data"] = {**data["data"], "image_size": size, "load_size": size}
        return estimate_step_memory(parse_recipe(data))

    torch.manual_seed(123)
    state = torch.get_rng_state()
    small, big, wide = est(32, 2), est(64, 2), est(32, 8)
    assert torch.equal(torch.get_rng_state(), state)
    assert big.parameters == small.parameters > 0
    assert 3.5 < big.activations / small.activations < 4.5  # 4x the pixels
    assert 3.5 < wide.activations / small.activations < 4.5  # 4x the batch
    assert 60000 ** 2 * 2 * 4 < estimate_step_memory(parse_recipe(
        {**_recipe(), "data": {**_recipe()["data"], "image_size": 60000, "load_size": 60000}})).total
    assert check_memory(parse_recipe(_recipe()), torch.device("cpu")) is not None  # the tiny recipe fits


# ----------------------------------------------------------------------------------- schedule on resume


def test_a_longer_schedule_on_resume_is_taken_and_said_in_one_line(tmp_path):
    short = _recipe(epochs=2, decay_epochs=1, checkpoint_every=6)
    run = tmp_path / "run"
    _train(run, short)
    longer = _recipe(epochs=4, decay_epochs=2, checkpoint_every=6)
    notes: list[str] = []
    trainer = _train(run, longer, resume=True, log=notes.append)
    notes = [n for n in notes if n != trainer.fast_paths()]  # the precision / fast-path line every fit says
    assert len(notes) == 1 and "\n" not in notes[0], notes
    note = notes[0]
    assert "train.epochs 2 -> 4" in note and "from step 12" in note
    assert "the learning rate is 0.000133333, decaying linearly each epoch from step 12 to step 24" in note
    # The new schedule's rate from the resumed epoch on: epochs 3 and 4 decay as a 4-epoch run's would.
    lrs = {r["step"]: r["lr"] for r in _records(run)}
    assert lrs[13] == pytest.approx(2e-4 * (1 - 1 / 3)) and lrs[19] == pytest.approx(2e-4 * (1 - 2 / 3))
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 24
    assert trainer.recipe.train.epochs == 4


def test_resuming_with_fewer_epochs_than_done_is_refused(tmp_path):
    run = tmp_path / "run"
    _train(run, _recipe(epochs=2, decay_epochs=1))
    with pytest.raises(CheckpointError, match="past the 1 epoch"):
        _train(run, _recipe(epochs=1, decay_epochs=0), resume=True)


# ------------------------------------------------------------------------------------------ image pools


def test_pool_entries_restored_on_the_cpu_join_the_runs_device():
    pool = ImagePool(4, seed=0)
    pool.query(torch.randn(4, 1, 2, 2))
    restored = ImagePool(4, seed=1)
    restored.load_state_dict(pool.state_dict())  # as a resumed run reads it: on the CPU
    # A resumed CUDA run queries with tensors on the GPU; the meta device stands in for it here.
    out = restored.query(torch.empty(3, 1, 2, 2, device="meta"))
    assert out.device.type == "meta"
    assert {img.device.type for img in restored.images} == {"meta"}


# ------------------------------------------------------------------------------------------------ DDP



_torchrun = ddp_fit_command


def test_ddp_kill_and_resume_equals_the_uninterrupted_ddp_run_per_process(tmp_path):
    data = _recipe(epochs=2, decay_epochs=1, checkpoint_every=2, log_every=1, sample_every=0, batch_size=1)
    data["method"] = {**data["method"], "norm": "batch"}  # unsynchronised running statistics differ per process
    recipe_file = _write(tmp_path, data)
    full = tmp_path / "full"
    res = subprocess.run(_torchrun(recipe_file, full), env=ENV, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]

    run = tmp_path / "killed"
    proc = subprocess.Popen(_torchrun(recipe_file, run), env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    _wait_for(lambda: (run / "checkpoints" / "last.pt").exists() and len(_records(run)) >= 3, proc=proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = load_checkpoint(run / "checkpoints" / "last.pt")["step"]
    res = subprocess.run(_torchrun(recipe_file, run, "--resume"), env=ENV, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    a = load_checkpoint(full / "checkpoints" / "last.pt")
    b = load_checkpoint(run / "checkpoints" / "last.pt")
    assert killed_at < a["step"] == b["step"] == 12
    assert len(b["ranks"]) == 2
    # Each process's pools, pool generators and RNG states differ from the other's, and each equals its own in
    # the uninterrupted run; so do the batch-norm running statistics of each process.
    assert _differences(a["ranks"][0]["losses"], a["ranks"][1]["losses"]) != []
    assert _differences(a["ranks"][0]["buffers"], a["ranks"][1]["buffers"]) != []
    assert _differences(a["ranks"], b["ranks"]) == []
    assert _differences(a["method"], b["method"]) == [] and _differences(a["opt_g"], b["opt_g"]) == []


def test_ddp_runs_an_mdi_recipe_whose_losses_leave_the_generators_unused(tmp_path):
    data = _recipe(epochs=1, decay_epochs=0, batch_size=1, checkpoint_every=100)
    data["losses"] = {"domain": {"weight": 1.0}, "triplet_divs": {"weight": 0.1}}  # neither reads G_IA or G_IB
    recipe_file = _write(tmp_path, data)
    res = subprocess.run(_torchrun(recipe_file, tmp_path / "run"), env=ENV, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    state = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert state["step"] == 6 and state["finished"]
