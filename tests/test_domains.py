"""Any number of domains, and what FDN asked of the core: named domains, per-step pairs, losses under several
names, trainable losses, per-group optimiser settings, critic steps and recipe-named augmentations."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass

import pytest
import torch
from torch import nn

from domadapt import registry
from domadapt.api import prepare_run_dir
from domadapt.data.base import TensorImages
from domadapt.data.unaligned import UnalignedPairs, draw_pairs
from domadapt.errors import RecipeError
from domadapt.losses.base import ConstraintLoss
from domadapt.losses.fdn import AppearanceCompatLoss, PlaceDomainLoss
from domadapt.recipe import parse_recipe
from domadapt.tasks import TaskEnv
from domadapt.testing import ddp_fit, tiny_recipe_data
from domadapt.train.checkpoint import load_checkpoint
from domadapt.train.trainer import Trainer, build_method


def shapes(domain: str = "A", count: int = 6, size: int = 128) -> dict:
    return {"name": "synthetic_shapes", "domain": domain, "size": size, "count": count}


def fdn_data(n_domains: int = 3, **train) -> dict:
    domains = {f"d{i}": shapes("AB"[i % 2], count=4 + i) for i in range(n_domains)}
    return {
        "name": "fdn_tiny", "seed": 3,
        "data": {"domains": domains, "image_size": 128, "channels": 1, "flip": True},
        "method": {"name": "fdn", "base": 8, "place_channels": 8, "appearance_dim": 4},
        "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.003},
                   "place_domain": {"weight": 0.01}},
        "train": {"epochs": 2, "decay_epochs": 0, "batch_size": 2, "steps_per_epoch": 3, "device": "cpu",
                  "checkpoint_every": 2, "sample_every": 0, "log_every": 1, "lr": 1e-3, **train},
    }


def fit(tmp_path, name, data, **kw):
    recipe = parse_recipe(data)
    run = tmp_path / name
    if not kw.get("resume"):
        prepare_run_dir(run, recipe)
    trainer = Trainer(recipe, run, show_progress=False, **kw)
    trainer.fit()
    return trainer, run


# --------------------------------------------------------------------------------------------- the recipe
def test_the_two_domain_spelling_reads_and_saves_as_before():
    recipe = parse_recipe(tiny_recipe_data())
    assert recipe.domain_names == ("A", "B")
    assert (recipe.source.domain, recipe.target.domain) == ("A", "B")
    data = recipe.to_dict()["data"]
    assert "domains" not in data and "augment" not in data
    assert data["source"]["name"] == "synthetic_shapes" and data["target"]["domain"] == "B"


def test_domains_as_a_mapping_name_the_tasks_source_and_target():
    data = fdn_data(4)
    data["data"].update(source="d2", target="d0")
    recipe = parse_recipe(data)
    assert recipe.domain_names == ("d0", "d1", "d2", "d3")
    assert (recipe.source_domain, recipe.target_domain) == ("d2", "d0")
    assert recipe.source.config.count == 6
    saved = recipe.to_dict()["data"]
    assert list(saved["domains"]) == ["d0", "d1", "d2", "d3"] and saved["source"] == "d2"
    assert parse_recipe(json.loads(json.dumps(recipe.to_dict()))).to_dict() == recipe.to_dict()


def test_domains_as_a_list_are_lettered_and_the_first_two_are_the_tasks():
    data = fdn_data(3)
    data["data"]["domains"] = list(data["data"]["domains"].values())
    recipe = parse_recipe(data)
    assert recipe.domain_names == ("A", "B", "C")
    assert (recipe.source_domain, recipe.target_domain) == ("A", "B")


@pytest.mark.parametrize("change, path, words", [
    ({"source": "nowhere"}, "data.source", "unknown domain 'nowhere'; the recipe's domains: d0, d1, d2"),
    ({"source": {"name": "synthetic_shapes"}}, "data.source", "names one of the domains"),
    ({"source": "d1", "target": "d1"}, "data.target", "both domain 'd1'"),
    ({"domains": {"only": {"name": "synthetic_shapes"}}}, "data.domains", "at least two domains"),
    ({"domains": "d0"}, "data.domains", "expected a mapping of domain names"),
    ({"domains": {"d0": {"name": "no_such_source"}, "d1": {"name": "synthetic_shapes"}}}, "data.domains.d0.name",
     "no_such_source"),
])
def test_bad_domains_are_one_clear_error_at_their_key(change, path, words):
    data = fdn_data(3)
    data["data"].update(change)
    with pytest.raises(RecipeError) as err:
        parse_recipe(data)
    assert err.value.key_path == path and words in str(err.value)


def test_a_two_domain_method_refuses_three_domains_and_fdn_takes_them():
    data = fdn_data(3)
    mdi = copy.deepcopy(data)
    mdi["method"] = {"name": "mdi"}
    mdi["losses"] = {"cycle": {"weight": 10.0}}
    with pytest.raises(RecipeError, match="method 'mdi' takes exactly 2 domains, the recipe gives 3"):
        parse_recipe(mdi)
    assert parse_recipe(data).method.cls.domain_count == (2, None)


def test_one_loss_class_under_several_names_with_use():
    data = fdn_data(2)
    data["losses"]["rec_l1"] = {"use": "reconstruction", "kind": "l1", "weight": 0.5}
    recipe = parse_recipe(data)
    specs = {s.name: s for s in recipe.losses}
    assert specs["rec_l1"].use == "reconstruction" and specs["rec_l1"].cls is specs["reconstruction"].cls
    assert specs["rec_l1"].config.kind == "l1" and specs["reconstruction"].config.kind == "l2"
    assert recipe.to_dict()["losses"]["rec_l1"] == {"use": "reconstruction", "weight": 0.5, "kind": "l1"}
    data["losses"]["rec_l1"]["use"] = "reconstructoin"
    with pytest.raises(RecipeError) as err:
        parse_recipe(data)
    assert err.value.key_path == "losses.rec_l1.use" and "reconstructoin" in str(err.value)


def test_fdn_losses_do_not_feed_image_losses_and_an_odd_batch_is_refused():
    data = fdn_data(2)
    data["losses"]["adversarial"] = {"weight": 1.0}
    with pytest.raises(RecipeError, match="loss 'adversarial' needs x_ab, x_ba, which method 'fdn' does not"):
        parse_recipe(data)
    data = fdn_data(2, batch_size=3)
    with pytest.raises(RecipeError, match="train.batch_size must be even") as err:
        parse_recipe(data)
    assert err.value.key_path == "train.batch_size"


def test_optimiser_groups_fall_back_to_the_train_section():
    data = fdn_data(2, beta1=0.9, weight_decay=1e-5, discriminator={"lr": 1e-5, "beta2": 0.99})
    train = parse_recipe(data).train
    assert train.adam("generator") == {"lr": 1e-3, "betas": (0.9, 0.999), "weight_decay": 1e-5}
    assert train.adam("discriminator") == {"lr": 1e-5, "betas": (0.9, 0.99), "weight_decay": 1e-5}
    data["train"]["generator"] = {"lr": -1.0}
    with pytest.raises(RecipeError) as err:
        parse_recipe(data)
    assert err.value.key_path == "train.generator.lr"


# ------------------------------------------------------------------------------------------------ pairs
def _old_two_domain_indices(n_a, n_b, length, seed, epoch):
    # The two-domain sampler as it was before more domains existed (kept here to pin its draws).
    key = 0
    for k in (seed, epoch, 1):
        key = (key * 1_000_003 + int(k) + 0x9E3779B9) % (2**63 - 1)
    g = torch.Generator().manual_seed(key)
    reps = -(-length // n_a)
    index_a = torch.cat([torch.randperm(n_a, generator=g) for _ in range(reps)])[:length]
    return index_a, torch.randint(0, n_b, (length,), generator=g)


def test_two_domains_draw_exactly_what_they_drew_before():
    a, b = TensorImages(torch.rand(5, 1, 8, 8)), TensorImages(torch.rand(9, 1, 8, 8))
    pairs = UnalignedPairs(a, b, 8, 8, True, 1, seed=4)
    for epoch in (0, 3):
        pairs.set_epoch(epoch)
        old_a, old_b = _old_two_domain_indices(5, 9, 9, 4, epoch)
        assert torch.equal(pairs.index_a, old_a) and torch.equal(pairs.index_b, old_b)
    x_a, x_b, pair = pairs[2]
    assert pair.tolist() == [0, 1]


def test_pairs_are_two_distinct_domains_drawn_uniformly_per_step_and_redrawn_per_epoch():
    p = draw_pairs(4, 6000, seed=1, epoch=0)
    assert bool((p[:, 0] != p[:, 1]).all())
    counts = torch.zeros(4, 4)
    for i, j in p.tolist():
        counts[i, j] += 1
    off = counts[~torch.eye(4, dtype=torch.bool)] / 6000
    assert float(off.min()) > 0.07 and float(off.max()) < 0.097  # 1/12 = 0.083 each
    assert torch.equal(p, draw_pairs(4, 6000, seed=1, epoch=0))
    assert not torch.equal(p[:50], draw_pairs(4, 50, seed=1, epoch=1))
    assert not torch.equal(p[:50], draw_pairs(4, 50, seed=2, epoch=0))
    assert torch.equal(draw_pairs(2, 5, 0, 0), torch.tensor([[0, 1]] * 5))


def test_every_item_of_a_step_comes_from_the_steps_pair():
    domains = [TensorImages(torch.full((n, 1, 8, 8), float(k) / 4)) for k, n in enumerate((3, 4, 5, 6))]
    pairs = UnalignedPairs(domains[0], domains[1], 8, 8, False, 1, seed=0, length=40, more=domains[2:],
                           step_size=4)
    for step in range(10):
        items = [pairs[p] for p in range(4 * step, 4 * step + 4)]
        first, second = items[0][2].tolist()
        assert first != second
        for x_a, x_b, pair in items:
            assert pair.tolist() == [first, second]
            assert float(x_a.mean()) == pytest.approx(first / 4 * 2 - 1)  # the image really is that domain's
            assert float(x_b.mean()) == pytest.approx(second / 4 * 2 - 1)
    seen = {tuple(pairs.pairs[s].tolist()) for s in range(10)}
    assert len(seen) > 3


# ------------------------------------------------------------------------------------------- training
def test_a_three_domain_fdn_run_resumes_exactly(tmp_path):
    data = fdn_data(3)
    full_trainer, full = fit(tmp_path, "full", data)
    _, part = fit(tmp_path, "part", data, stop_at_step=3)
    assert load_checkpoint(part / "checkpoints" / "last.pt")["step"] == 3
    fit(tmp_path, "part", data, resume=True)
    a = load_checkpoint(full / "checkpoints" / "last.pt")
    b = load_checkpoint(part / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 6
    for k in a["method"]:
        assert torch.allclose(a["method"][k], b["method"][k], atol=1e-6), k
    records = [json.loads(line) for line in (full / "metrics.jsonl").read_text().splitlines()]
    assert {"reconstruction_all", "appearance_compat_all", "place_domain_all", "D_app", "D_place"} <= set(records[0])


def test_critic_steps_update_the_generator_side_every_nth_step(tmp_path, monkeypatch):
    data = fdn_data(2, critic_steps=3, epochs=1)
    seen = []
    original = torch.optim.Adam.step

    def step(self, *args, **kwargs):
        seen.append(len(self.param_groups[0]["params"]))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", step)
    trainer, run = fit(tmp_path, "critic", data)
    opt_g, opt_d = trainer._state[2], trainer._state[3]
    n_g, n_d = len(opt_g.param_groups[0]["params"]), len(opt_d.param_groups[0]["params"])
    # Step 1: generator then discriminators; steps 2 and 3: discriminators only.
    assert seen == [n_g, n_d, n_d, n_d]
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert "reconstruction_all" in records[0] and "reconstruction_all" not in records[1]
    assert all("D_app" in r for r in records)


def test_optimisers_take_their_groups_settings(tmp_path):
    data = fdn_data(2, epochs=1, beta1=0.9, weight_decay=1e-5, discriminator={"lr": 2e-5})
    trainer, _ = fit(tmp_path, "groups", data)
    g, d = trainer._state[2].param_groups[0], trainer._state[3].param_groups[0]
    assert (g["initial_lr"], g["betas"], g["weight_decay"]) == (1e-3, (0.9, 0.999), 1e-5)
    assert (d["initial_lr"], d["betas"], d["weight_decay"]) == (2e-5, (0.9, 0.999), 1e-5)


class _LearnedScale(ConstraintLoss):
    """A loss with a trainable parameter and a frozen net: the scale is trained, the net is not."""

    needs = ("x_a", "rec_a")

    @dataclass
    class Config:
        start: float = 1.0

    def __init__(self, config=None):
        super().__init__(config)
        self.log_scale = nn.Parameter(torch.tensor(float(self.config.start)))
        self.frozen = nn.Conv2d(1, 1, 1).requires_grad_(False)

    def forward(self, ctx):
        err = (self.frozen(ctx.rec_a.float()) - self.frozen(ctx.x_a.float())).pow(2).mean()
        return {"all": err * torch.exp(-self.log_scale) + self.log_scale}


def test_a_losss_trainable_parameters_are_optimised_and_checkpointed_and_frozen_nets_are_not(tmp_path):
    registry.register("losses", "learned_scale_test", _LearnedScale)
    try:
        data = fdn_data(2, epochs=1)
        data["losses"]["learned_scale_test"] = {"weight": 1.0, "start": 2.0}
        trainer, run = fit(tmp_path, "learned", data)
        loss = dict((n, l) for n, _, l in trainer._state[1])["learned_scale_test"]
        frozen_before = _LearnedScale(_LearnedScale.Config(2.0)).frozen.weight  # not the same init: check grads
        assert loss.log_scale.item() != 2.0
        assert loss.frozen.weight.grad is None and frozen_before.grad is None
        state = load_checkpoint(run / "checkpoints" / "last.pt")
        assert set(state["loss_params"]["learned_scale_test"]) == {"log_scale"}
        assert float(state["loss_params"]["learned_scale_test"]["log_scale"]) == loss.log_scale.item()
    finally:
        registry._local["domadapt.losses"].pop("learned_scale_test", None)
        registry.refresh()


# ------------------------------------------------------------------------------------------- the losses
class _Recorder(nn.Module):
    def __init__(self):
        super().__init__()
        self.calls = []

    def stack(self, first, second):
        self.calls.append((first.detach().clone(), second.detach().clone()))
        return torch.cat((first, second), dim=1)

    def predict(self, stacked):
        return stacked[:, :1] * 0 + stacked[:, 1:2]


def _ctx(n=4):
    torch.manual_seed(0)
    method = nn.Module()
    method.D_app, method.D_place = _Recorder(), _Recorder()
    ids = lambda base: torch.arange(base, base + n, dtype=torch.float).view(n, 1, 1, 1)  # noqa: E731
    return type("Ctx", (), {"method": method, "p_a": ids(0), "p_b": ids(100), "a_a": ids(10), "a_b": ids(110)})()


def test_appearance_compat_swaps_appearance_codes_across_the_pair_and_flips_targets_for_the_autoencoder():
    ctx = _ctx()
    loss = AppearanceCompatLoss()
    g = loss(ctx)["all"]
    first, second = ctx.method.D_app.calls[0]
    assert first.flatten().tolist() == [0, 1, 2, 3, 100, 101, 102, 103] * 2
    assert second.flatten().tolist() == [10, 11, 12, 13, 110, 111, 112, 113, 110, 111, 112, 113, 10, 11, 12, 13]
    d = loss.discriminator_loss(ctx)["D_app"]
    real, fake = second[:8, :1].flatten(), second[8:, :1].flatten()
    assert float(d) == pytest.approx(0.5 * (float(((real - 1) ** 2).mean()) + float((fake ** 2).mean())))
    assert float(g) == pytest.approx(0.5 * (float(((fake - 1) ** 2).mean()) + float((real ** 2).mean())))


@pytest.mark.parametrize("fakes, expected", [
    ("paper", [2, 3, 102, 103, 102, 103, 2, 3]),       # (A1, B2), (B1, A2): each code once per role
    ("reference", [2, 3, 102, 103, 100, 101, 2, 3]),   # (A1, B1), (B1, A2): the reference code's pairs
])
def test_place_domain_pairs_same_domain_halves_as_real_and_cross_domain_halves_as_fake(fakes, expected):
    ctx = _ctx()
    PlaceDomainLoss(PlaceDomainLoss.Config(fakes=fakes)).discriminator_loss(ctx)
    first, second = ctx.method.D_place.calls[0]
    assert first.flatten().tolist() == [0, 1, 100, 101, 0, 1, 100, 101]
    assert second.flatten().tolist() == expected


# -------------------------------------------------------------------------------------- tasks, augment
def test_task_env_turns_task_letters_into_the_recipes_domain_names():
    env = TaskEnv(method=None, method_name="fdn", source=None, target=None, image_size=8, channels=1,
                  device=torch.device("cpu"), domains={"winter": 1, "spring": 2, "fall": 3},
                  source_domain="spring", target_domain="winter")
    assert [env.domain_name(d) for d in ("A", "b", "fall", "winter")] == ["spring", "winter", "fall", "winter"]


def test_augmentations_named_in_the_recipe_run_on_every_domain_from_the_items_seed(tmp_path):
    assert {"flip", "crop", "color_jitter", "perspective"} <= set(registry.list_names("transforms"))
    data = fdn_data(3)
    data["data"]["augment"] = [{"name": "perspective", "scale": 0.2}, {"name": "flip"}]
    recipe = parse_recipe(data)
    assert [s.name for s in recipe.augment] == ["perspective", "flip"]
    assert recipe.to_dict()["data"]["augment"][0] == {"name": "perspective", "scale": 0.2, "p": 1.0}
    trainer = Trainer(recipe, tmp_path / "aug", show_progress=False)
    pairs = trainer._data()
    again = Trainer(recipe, tmp_path / "aug2", show_progress=False)._data()
    assert len(pairs.transforms) == 2
    for position in (0, 5):
        one, two = pairs[position], again[position]
        assert torch.equal(one[0], two[0]) and torch.equal(one[1], two[1])
    plain = copy.deepcopy(data)
    del plain["data"]["augment"]
    plain_pairs = Trainer(parse_recipe(plain), tmp_path / "p", show_progress=False)._data()
    assert not torch.equal(plain_pairs[0][0], pairs[0][0])  # the warp changed the image
    data["data"]["augment"] = [{"name": "warp"}]
    with pytest.raises(RecipeError) as err:
        parse_recipe(data)
    assert err.value.key_path == "data.augment[0].name"


def test_a_perceptual_loss_without_its_pretrained_weights_stops_the_recipe_at_its_key(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    data = fdn_data(2)
    data["losses"]["rec_feat"] = {"use": "perceptual", "backbone": "resnet18", "layers": [1], "weight": 1.0}
    with pytest.raises(RecipeError) as err:
        parse_recipe(data)
    assert err.value.key_path == "losses.rec_feat" and "resnet18" in str(err.value)
    data["losses"]["rec_feat"]["pretrained"] = False
    assert parse_recipe(data).losses[-1].use == "perceptual"


def _linear_fdn(batch: int) -> dict:
    domains = {f"d{i}": {"name": "synthetic_shapes", "domain": "AB"[i % 2], "size": 8, "count": 8, "seed": i}
               for i in range(3)}
    return {"name": "fdn_ddp", "seed": 1,
            "data": {"domains": domains, "image_size": 8, "channels": 1, "flip": False},
            "method": {"name": "fdn", "arch": "linear", "place_channels": 5, "appearance_dim": 3},
            "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.1}},
            "train": {"epochs": 1, "decay_epochs": 0, "batch_size": batch, "device": "cpu", "lr": 1e-3,
                      "checkpoint_every": 100, "sample_every": 0, "log_every": 1}}


def test_two_process_ddp_fdn_over_three_domains_matches_one_process(tmp_path):
    import yaml

    _, single = fit(tmp_path, "single", _linear_fdn(2))
    recipe_file = tmp_path / "ddp.yaml"
    recipe_file.write_text(yaml.safe_dump(_linear_fdn(1)))
    ddp_fit(recipe_file, tmp_path / "ddp")
    a = load_checkpoint(single / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "ddp" / "checkpoints" / "last.pt")
    assert a["steps_per_epoch"] == b["steps_per_epoch"] == 4
    # Both processes of a step take their images from the step's pair, so the global batch is the one-process
    # batch; Adam bounds each weight's move by about lr a step, hence the tolerance (as for MDI's DDP test).
    worst = max(float((v - b["method"][k]).abs().max()) for k, v in a["method"].items())
    moved = max(float((v - b["method"][k]).abs().max()) for k, v in
                build_method(parse_recipe(_linear_fdn(2))).state_dict().items())
    assert worst <= 1e-4 * moved + 1e-6, (worst, moved)
    assert "D_place" not in (tmp_path / "ddp" / "metrics.jsonl").read_text()  # D_place unused: DDP copes
