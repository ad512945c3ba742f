"""train.channels_last: auto (domadapt.train.layout): the layout is measured, side-effect free, and kept."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from domadapt.api import prepare_run_dir
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train import layout as layout_module
from domadapt.train.checkpoint import load_checkpoint, rng_state
from domadapt.train.layout import LayoutChoice, measure_channels_last
from domadapt.train.precision import resolve_precision
from domadapt.train.trainer import Trainer, build_losses, build_method, load_method


def _auto(**train) -> dict:
    data = tiny_recipe_data()
    data["train"].update(channels_last="auto", **train)
    return data


def _state_of(method) -> dict:
    return {k: v.detach().clone() for k, v in method.state_dict().items()}


def test_measuring_leaves_the_method_losses_and_generators_as_they_were():
    recipe = parse_recipe(_auto())
    method = build_method(recipe)
    losses = build_losses(recipe, "cpu")
    for i, (_, _, loss) in enumerate(losses):
        loss.seed_state(i)
    before, pools = _state_of(method), [json.dumps(str(loss.extra_state_dict())) for _, _, loss in losses]
    rng = rng_state()
    choice = measure_channels_last(method, losses, ((2, 1, 16, 16), (2, 1, 16, 16)), torch.device("cpu"),
                                   resolve_precision("fp32", torch.device("cpu")))
    assert isinstance(choice.channels_last, bool)
    assert set(choice.seconds) == {"channels_last", "contiguous"} and all(v > 0 for v in choice.seconds.values())
    assert choice.channels_last == (choice.seconds["channels_last"] < choice.seconds["contiguous"])
    assert "measured" in choice.describe()
    after = _state_of(method)
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert all(p.grad is None for p in method.parameters())
    # the original stays contiguous: only the copy changed layout
    assert not any(p.is_contiguous(memory_format=torch.channels_last) and not p.is_contiguous()
                   for p in method.parameters() if p.ndim == 4)
    assert [json.dumps(str(loss.extra_state_dict())) for _, _, loss in losses] == pools
    now = rng_state()
    assert torch.equal(now["torch"], rng["torch"]) and now["python"] == rng["python"]
    assert np.array_equal(now["numpy"]["keys"].numpy(), rng["numpy"]["keys"].numpy())


@pytest.mark.parametrize("measured", [True, False])
def test_auto_trains_in_the_measured_layout_keeps_it_on_resume_and_eval(tmp_path, monkeypatch, measured):
    calls = []

    def fake(method, losses, shapes, device, precision, repeats=2, domains=("A", "B")):
        calls.append(shapes)
        return LayoutChoice(measured, "measured (test)", {"channels_last": 1.0, "contiguous": 2.0})

    monkeypatch.setattr("domadapt.train.trainer.measure_channels_last", fake)
    recipe = parse_recipe(_auto())
    run = tmp_path / "run"
    prepare_run_dir(run, recipe)
    trainer = Trainer(recipe, run, show_progress=False, stop_at_step=2)
    trainer.fit()
    assert calls == [((2, 1, 16, 16), (2, 1, 16, 16))]  # batch, channels and size of the recipe
    assert trainer.layout.channels_last is measured
    convs = [p for p in trainer.method.parameters() if p.ndim == 4 and p.shape[1] > 1 and p.shape[2] > 1]
    assert {p.is_contiguous(memory_format=torch.channels_last) for p in convs} == {measured}
    assert load_checkpoint(run / "checkpoints" / "last.pt")["channels_last"] is measured
    # resumed: the checkpoint's layout, not a new measurement
    resumed = Trainer(recipe, run, show_progress=False, resume=True, stop_at_step=3)
    resumed.fit()
    assert len(calls) == 1 and resumed.layout.channels_last is measured
    assert "checkpoint" in resumed.layout.reason
    loaded = load_method(recipe, run, "cpu")
    assert {p.is_contiguous(memory_format=torch.channels_last)
            for p in loaded.parameters() if p.ndim == 4 and p.shape[1] > 1 and p.shape[2] > 1} == {measured}


def test_an_explicit_layout_is_not_measured(tmp_path, monkeypatch):
    def fail(*a, **k):
        raise AssertionError("measured although the recipe says the layout")

    monkeypatch.setattr(layout_module, "measure_channels_last", fail)
    monkeypatch.setattr("domadapt.train.trainer.measure_channels_last", fail)
    data = tiny_recipe_data()
    data["train"].update(channels_last=True)
    recipe = parse_recipe(data)
    prepare_run_dir(tmp_path / "r", recipe)
    trainer = Trainer(recipe, tmp_path / "r", show_progress=False, stop_at_step=1)
    trainer.fit()
    assert trainer.layout == LayoutChoice(True, "train.channels_last")
    assert "channels_last on (train.channels_last)" in trainer.fast_paths()


def test_a_data_parallel_run_takes_rank_0s_measured_layout(tmp_path):
    import yaml

    from domadapt.testing import ddp_fit

    data = _auto(epochs=1, decay_epochs=0, checkpoint_every=100, batch_size=1)
    data["losses"]["adversarial"] = {"weight": 1.0, "pool_size": 0}
    recipe_file = tmp_path / "ddp.yaml"
    recipe_file.write_text(yaml.safe_dump(data))
    proc = ddp_fit(recipe_file, tmp_path / "ddp")
    state = load_checkpoint(tmp_path / "ddp" / "checkpoints" / "last.pt")
    assert isinstance(state["channels_last"], bool)
    said = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "layout:" in ln]
    assert len(said) == 1  # rank 0 alone measures and says it; every rank trains in its choice
    assert said[0].split("layout: ")[1].startswith("channels_last" if state["channels_last"] else "contiguous")


def test_auto_measures_a_multi_domain_recipe_on_one_pair_of_its_domains(tmp_path):
    domains = {f"d{i}": {"name": "synthetic_shapes", "domain": "AB"[i % 2], "size": 8, "count": 4, "seed": i}
               for i in range(3)}
    data = {"name": "fdn_auto", "seed": 1, "data": {"domains": domains, "image_size": 8, "channels": 1,
                                                    "flip": False},
            "method": {"name": "fdn", "arch": "linear", "place_channels": 5, "appearance_dim": 3},
            "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.1}},
            "train": {"epochs": 1, "decay_epochs": 0, "batch_size": 2, "device": "cpu", "checkpoint_every": 100,
                      "sample_every": 0, "log_every": 1, "report": False, "channels_last": "auto"}}
    recipe = parse_recipe(data)
    prepare_run_dir(tmp_path / "fdn", recipe)
    lines: list[str] = []
    trainer = Trainer(recipe, tmp_path / "fdn", show_progress=False, log=lines.append)
    trainer.fit()
    assert "measured" in trainer.layout.reason
    assert any("layout:" in line for line in lines)
