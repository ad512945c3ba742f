"""A classification head's checkpoint: a task stopped after a head's epoch continues from it and ends exactly as
an uninterrupted one (plain and adapting heads, a method that draws from the batch generator at setup among
them); a finished head is taken as it ended; another training, or checkpoints off, start over."""

from __future__ import annotations

import pytest
from test_digits_task import make_env, make_task

from domadapt.testing import stop_after_head_checkpoint


def run(tmp_path, lines, protocols, adaptation=None, **options):
    task = make_task(protocols=protocols, adaptation=adaptation, epochs=2, **options)
    return task.run(make_env(run_dir=tmp_path, log=lines.append, seed=2))


def scores(result) -> dict:
    return {row: (d["accuracy"], d.get("adaptation_log")) for row, d in result.details.items()}


@pytest.mark.parametrize("protocols, adaptation", [
    (["source_only"], None),
    (["head_adaptation"], {"name": "dann"}),
    (["head_adaptation"], {"name": "cycada", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 1}),
])
def test_a_task_stopped_after_an_epoch_continues_and_ends_as_an_uninterrupted_one(tmp_path, monkeypatch,
                                                                                   protocols, adaptation):
    lines: list[str] = []
    whole = scores(run(tmp_path / "whole", lines, protocols, adaptation))
    without = scores(run(tmp_path / "off", lines, protocols, adaptation, checkpoint_heads=False))
    assert without == whole  # checkpointing changes nothing that is computed
    assert not (tmp_path / "off" / "task_checkpoints").exists()
    stop_after_head_checkpoint(monkeypatch)  # the process ends after epoch 1's checkpoint
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "stopped", lines, protocols, adaptation)
    lines.clear()
    resumed = scores(run(tmp_path / "stopped", lines, protocols, adaptation))
    assert any("continued from its checkpoint after epoch 1" in line for line in lines)
    assert resumed == whole
    row = list(whole)[0]
    assert (tmp_path / "stopped" / "task_checkpoints" / "classification" / f"se_{row}_seed2.pt").is_file()
    if adaptation:
        assert [e["epoch"] for e in whole[row][1]] == [1, 2]


def test_a_finished_head_is_taken_as_it_ended_and_another_training_starts_over(tmp_path):
    lines: list[str] = []
    first = scores(run(tmp_path, lines, ["source_only"]))
    lines.clear()
    assert scores(run(tmp_path, lines, ["source_only"])) == first
    assert any("(finished)" in line for line in lines)
    lines.clear()
    run(tmp_path, lines, ["source_only"], lr=0.002)  # another training: its checkpoint is not this one's
    assert not any("continued" in line for line in lines)
