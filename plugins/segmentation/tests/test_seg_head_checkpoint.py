"""A segmentation head's checkpoint: a training stopped after an epoch continues from it and ends exactly as an
uninterrupted one (plain and adapting heads); a finished head is taken as it ended; another training starts over."""

from __future__ import annotations

import pytest
import torch
from test_seg_adaptation import TargetEntropy

from domadapt.config import build
from domadapt.head_training import HeadTraining
from domadapt.tasks import TaskEnv
from domadapt.testing import stop_after_head_checkpoint
from domadapt_segmentation.head_fit import fit_head
from domadapt_segmentation.inputs import TrainingSet
from domadapt_segmentation.task import SegmentationTask


def inputs(seed: int, n: int = 8) -> TrainingSet:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, 16, 24, generator=g) * 2 - 1
    y = (x[:, 0] > 0).to(torch.uint8) + (x[:, 1] > 0.5).to(torch.uint8)  # classes 0-2 from the pixels
    return TrainingSet(x.half(), y, [f"i{i}" for i in range(n)])


def fit(tmp_path, lines, adapt=False, **options):
    cfg = build(SegmentationTask.Config, {"epochs": 3, "batch_size": 2, "val_fraction": 0.25, "lr": 0.01,
                                          **options}, "task")
    env = TaskEnv(method=None, method_name="passthrough", source=None, target=None, image_size=[16, 24],
                  channels=3, device=torch.device("cpu"), seed=0, run_dir=tmp_path, log=lines.append)
    method = TargetEntropy(TargetEntropy.Config()) if adapt else None
    return fit_head(cfg, env, "mfnet", "source_only", inputs(0), 9, 3, adaptation=method,
                    target=inputs(1) if adapt else None)


def same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize("adapt", [False, True])
def test_a_head_stopped_after_an_epoch_continues_and_ends_as_an_uninterrupted_one(tmp_path, monkeypatch, adapt):
    lines: list[str] = []
    whole, whole_info = fit(tmp_path / "whole", lines, adapt)
    off, off_info = fit(tmp_path / "off", lines, adapt, checkpoint_heads=False)
    assert same(off, whole) and off_info == whole_info  # checkpointing changes nothing that is computed
    stop_after_head_checkpoint(monkeypatch)  # the process ends after epoch 1's checkpoint
    with pytest.raises(KeyboardInterrupt):
        fit(tmp_path / "stopped", lines, adapt)
    lines.clear()
    resumed, resumed_info = fit(tmp_path / "stopped", lines, adapt)
    assert any("continued from its checkpoint after epoch 1" in line for line in lines)
    assert same(resumed, whole) and resumed_info == whole_info
    assert (tmp_path / "stopped" / "task_checkpoints" / "segmentation" / "mfnet_source_only_seed3.pt").is_file()
    if adapt:
        assert [e["epoch"] for e in resumed_info["adaptation_log"]] == [1, 2, 3]


def test_a_finished_head_is_taken_as_it_ended_and_another_training_starts_over(tmp_path):
    lines: list[str] = []
    first, info = fit(tmp_path, lines)
    lines.clear()
    again, again_info = fit(tmp_path, lines)
    assert any("(finished)" in line for line in lines) and same(again, first) and again_info == info
    lines.clear()
    fit(tmp_path, lines, overlays=0, fast_inference=False)  # options that only change the scoring
    assert any("(finished)" in line for line in lines)
    lines.clear()
    other, _ = fit(tmp_path, lines, lr=0.02)  # another training: its checkpoint is not this one's
    assert not any("continued" in line for line in lines) and not same(other, first)


def test_without_a_run_directory_or_with_checkpoints_off_nothing_is_written(tmp_path):
    lines: list[str] = []
    fit(tmp_path, lines, checkpoint_heads=False)
    assert not (tmp_path / "task_checkpoints").exists()


def test_a_run_stopped_during_its_task_resumes_there_and_gives_the_uninterrupted_table(tmp_path, monkeypatch):
    from test_seg_task import quiet_fit, recipe

    from domadapt.api import fit
    from domadapt.recipe import parse_recipe
    from domadapt.study.plan import _state

    data = recipe({"protocols": ["source_only", "target_only"], "epochs": 2, "val_fraction": 0.25,
                   "test_splits": ["test"]})
    whole = quiet_fit(data, tmp_path / "whole").task.rows
    saved, calls = HeadTraining.save_checkpoint, []

    def stop_in_the_second_head(self, *args, **kw):
        saved(self, *args, **kw)
        calls.append(self.name)
        if "target_only" in self.name:
            raise KeyboardInterrupt

    monkeypatch.setattr(HeadTraining, "save_checkpoint", stop_in_the_second_head)
    with pytest.raises(KeyboardInterrupt):
        quiet_fit(data, tmp_path / "stopped")
    monkeypatch.setattr(HeadTraining, "save_checkpoint", saved)
    # The passthrough method trains nothing, so the task's checkpoints are what the run resumes from.
    assert _state(tmp_path / "stopped", parse_recipe(data))[0] == "resume"
    lines: list[str] = []
    resumed = fit(parse_recipe(data), tmp_path / "stopped", resume=True, show_progress=False, log=lines.append)
    assert resumed.task.rows == whole
    assert any("source_only" in line and "(finished)" in line for line in lines)
    assert any("target_only" in line and "continued from its checkpoint after epoch 1" in line for line in lines)
