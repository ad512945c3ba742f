"""The SBADA-GAN head adaptation method (domadapt.adaptations.sbadagan): each group's loss moving only its own nets,
the class consistency, semantic and reconstruction terms against a hand computation, self-labelling (confident
pseudo-labels only, only after its share, both directions), the head learning from G_st's images, the fused
predictor, the nets and sizes, the options' errors, a short training and the conformance kit."""

from __future__ import annotations

import copy
import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from domadapt import registry
from domadapt.adaptation import AdaptationLoop, HeadSpec, train_adapted_head
from domadapt.adaptations.sbadagan import (SBADAGAN, FusedPredictor, NoiseGenerator, class_consistency_loss,
                                           discriminator_side, reset_parameters, self_label_loss, semantic_loss)
from domadapt.config import build
from domadapt.errors import RecipeError
from domadapt.head_training import HeadTraining

from adaptation_support import TinyHead, batches  # noqa: E402

K = 3
SMALL = {"ngf": 2, "n_blocks": 1, "noise_dim": 4, "noise_channels": 1, "ndf": 2, "n_layers_d": 1}


class Fn(nn.Module):
    """A parameter-free generator ``(x, z) -> fn(x)``."""

    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def forward(self, x, z=None):
        return self.fn(x)


def linear(seed: int, size: int = 8, scale: float = 1.0) -> nn.Module:
    """A fixed linear classifier of ``size x size`` one-channel images (no norm, no dropout)."""
    g = torch.Generator().manual_seed(seed)
    net = nn.Sequential(nn.Flatten(), nn.Linear(size * size, K))
    with torch.no_grad():
        net[1].weight.copy_(scale * torch.randn(K, size * size, generator=g))
        net[1].bias.copy_(torch.randn(K, generator=g))
    return net


def method_of(**options) -> SBADAGAN:
    return SBADAGAN(build(SBADAGAN.Config, {**SMALL, **options}))


def spec() -> HeadSpec:
    return HeadSpec.cross_entropy(K, lr=1e-2)


def prepared(steps: int = 10, head: nn.Module | None = None, **options):
    torch.manual_seed(0)
    method, head = method_of(**options), head if head is not None else TinyHead()
    data = batches(steps)
    method.spec = spec()
    method.setup(head, method.spec, data[0])
    return method, head, data


def params(*nets: nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for net in nets for p in net.parameters()]


def changed(before: list[torch.Tensor], *nets: nn.Module) -> bool:
    return any(not torch.equal(a, b) for a, b in zip(before, [p for net in nets for p in net.parameters()]))


def value(t: torch.Tensor) -> float:
    return float(t.detach())


# --- groups ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("self_label", ["source", "target"])
def test_each_groups_loss_moves_only_its_groups_parameters(self_label):
    method, head, data = prepared(self_label=self_label, self_label_after=0.0, self_label_threshold=0.0)
    nets = {"head": [head], "generators": [method.G_st, method.G_ts], "discriminators": [method.D_t, method.D_s],
            "source_classifier": [method.C_s]}
    with HeadTraining("sbadagan head", 10, "cpu", seed=0) as run:
        groups = method.groups(head)
        assert sorted(groups) == sorted(nets)
        for name, g in groups.items():
            run.optimizer(g.params, g.kind, g.lr, weight_decay=g.weight_decay, momentum=g.momentum, betas=g.betas,
                          group=name)
        for name, own in nets.items():
            losses, logs = method.losses(head, data[3])
            assert sorted(losses) == sorted(nets) and logs["self_label_applied"] == 1.0
            before = {k: params(*v) for k, v in nets.items()}
            run.step_groups({name: losses[name]}, 1)
            for other, other_nets in nets.items():
                assert changed(before[other], *other_nets) == (other == name), (name, other)
            if name == "generators":  # both generators learn from the generators' loss
                assert changed(before[name][:len(params(method.G_st))], method.G_st)
                assert changed(before[name][len(params(method.G_st)):], method.G_ts)


def test_groups_optimisers_are_the_official_ones_or_the_tasks():
    method, head, _ = prepared()
    groups = method.groups(head)
    g, d, s = groups["generators"], groups["discriminators"], groups["source_classifier"]
    assert (g.kind, g.lr, g.betas, g.weight_decay) == ("adam", 1e-4, (0.5, 0.999), 2e-5)
    assert (d.kind, d.lr, d.betas, d.weight_decay) == ("adam", 1e-4, (0.5, 0.999), 2e-5)
    assert (s.kind, s.lr, s.momentum, s.weight_decay) == ("sgd", 0.01, 0.0, 2e-5)
    assert groups["head"].kind == "adam" and groups["head"].lr == 1e-2  # the task's
    ids = {k: {id(p) for p in v.params} for k, v in groups.items()}
    assert ids["generators"] == {id(p) for net in (method.G_st, method.G_ts) for p in net.parameters()}
    assert ids["source_classifier"] == {id(p) for p in method.C_s.parameters()}
    task, head, _ = prepared(source_optimizer="task")
    s = task.groups(head)["source_classifier"]
    assert (s.kind, s.lr) == ("adam", 1e-2)


def test_source_classifier_is_a_reinitialised_copy_of_the_head_and_not_in_the_state_dict():
    head = TinyHead()
    with torch.no_grad():
        for p in head.parameters():
            p.fill_(0.5)
    method, head, _ = prepared(head=head)
    assert type(method.C_s) is TinyHead and method.C_s is not head
    assert all(not torch.all(p == 0.5) for p in method.C_s.features[0].parameters())
    assert all(torch.all(p == 0.5) for p in head.parameters())  # the head is left alone
    keys = set(method.state_dict())
    assert {"C_s.features.0.weight", "G_st.project.weight", "D_t.model.0.weight", "pool_t.images",
            "pool_s.generator"} <= keys
    assert not any(k.startswith("head.") for k in keys)
    net = nn.Sequential(nn.Linear(3, 2), nn.BatchNorm1d(2))
    with torch.no_grad():
        net[1].weight.fill_(3.0)
    assert reset_parameters(net) is net and torch.all(net[1].weight == 1.0)


# --- the losses against hand computations -----------------------------------------------------------------------------


def fixed(**options):
    """A method whose generators are fixed maps and whose head and C_s are fixed linear classifiers."""
    method, _, data = prepared(head=linear(1), **options)
    head = linear(1)
    method.G_st = Fn(lambda x: -x)
    method.G_ts = Fn(lambda x: 0.5 * x + 0.1)
    method.C_s = linear(2)
    return method, head, data


def test_class_consistency_and_semantic_losses_match_a_hand_computation():
    weights = {"gan_weight": 0.3, "generator_class_weight": 0.7, "consistency_weight": 1.3, "semantic_weight": 0.4}
    method, head, data = fixed(self_label_after=1.0, **weights)
    batch = data[2]
    xs, ys, xt = batch.source, batch.labels, batch.target
    c_s = method.C_s
    consistency = F.cross_entropy(c_s(0.5 * -xs + 0.1), ys)  # C_s(G_ts(G_st(x_s))) against y_s
    translated = c_s(0.5 * xt + 0.1)  # C_s(G_ts(x_t))
    semantic = F.cross_entropy(translated, translated.argmax(1))
    supervised = F.cross_entropy(head(-xs), ys)  # C_t(G_st(x_s))
    source = F.cross_entropy(c_s(xs), ys)
    torch.testing.assert_close(class_consistency_loss(c_s, 0.5 * -xs + 0.1, ys), consistency)
    torch.testing.assert_close(semantic_loss(translated), semantic)
    losses, logs = method.losses(head, batch)
    assert logs["consistency"] == pytest.approx(value(consistency), rel=1e-5)
    assert logs["semantic"] == pytest.approx(value(semantic), rel=1e-5)
    assert logs["supervised"] == pytest.approx(value(supervised), rel=1e-5)
    assert logs["source"] == pytest.approx(value(source), rel=1e-5)
    assert value(losses["head"]) == pytest.approx(value(supervised), rel=1e-5)
    assert value(losses["source_classifier"]) == pytest.approx(value(source + 1.3 * consistency), rel=1e-5)
    expected_g = (0.3 * (logs["g_gan_st"] + logs["g_gan_ts"]) + 0.7 * value(supervised) + 1.3 * value(consistency)
                  + 0.4 * value(semantic))
    assert value(losses["generators"]) == pytest.approx(expected_g, rel=1e-5)
    # The GAN terms (least squares against "real") and the discriminators' (real 1, the current fakes 0).
    with torch.no_grad():
        d_t, d_s = method.D_t, method.D_s
        g_st = F.mse_loss(d_t(-xs), torch.ones_like(d_t(-xs)))
        d_loss = (F.mse_loss(d_t(xt), torch.ones_like(d_t(xt))) + d_t(-xs).pow(2).mean()
                  + F.mse_loss(d_s(xs), torch.ones_like(d_s(xs))) + d_s(0.5 * xt + 0.1).pow(2).mean())
    assert logs["g_gan_st"] == pytest.approx(value(g_st), rel=1e-4)
    assert value(losses["discriminators"]) == pytest.approx(value(d_loss), rel=1e-4)
    assert "self_label" not in logs and logs["self_label_applied"] == 0.0


def test_reconstruction_matches_a_hand_computation():
    method, head, data = fixed(self_label_after=1.0, reconstruction_weight=0.5)
    batch = data[1]
    xs, xt = batch.source, batch.target
    rec = F.mse_loss(0.5 * -xs + 0.1, xs) + F.mse_loss(-(0.5 * xt + 0.1), xt)
    losses, logs = method.losses(head, batch)
    assert logs["reconstruction"] == pytest.approx(value(rec), rel=1e-5)
    off, _, _ = fixed(self_label_after=1.0)
    assert "reconstruction" not in off.losses(head, batch)[1]
    base = value(off.losses(head, batch)[0]["generators"])
    assert value(losses["generators"]) - base == pytest.approx(0.5 * value(rec), rel=1e-4)


@pytest.mark.parametrize("both", [False, True])
def test_class_consistency_reaches_g_st_only_with_consistency_both(both):
    method, head, data = prepared(consistency_both=both, gan_weight=0.0, generator_class_weight=0.0,
                                  semantic_weight=0.0, self_label_after=1.0)
    losses, _ = method.losses(head, data[0])
    grads = torch.autograd.grad(losses["generators"], list(method.G_st.parameters()) + list(method.G_ts.parameters()),
                                allow_unused=True)
    st, ts = grads[:len(list(method.G_st.parameters()))], grads[len(list(method.G_st.parameters())):]
    assert any(g is not None and g.abs().sum() > 0 for g in ts)
    assert any(g is not None and g.abs().sum() > 0 for g in st) == both


# --- self-labelling ---------------------------------------------------------------------------------------------------


def test_self_labelling_by_the_head_trains_c_s_on_confident_pseudo_labels_only_after_its_share():
    method, head, data = fixed(self_label="source", self_label_after=0.5)
    assert method.self_label_step(10) == 5
    xt = data[5].target
    with torch.no_grad():
        probs = F.softmax(head(xt), 1)
    confidence, pseudo = probs.max(1)
    threshold = float(confidence.median())
    method.config.self_label_threshold = threshold
    keep = confidence >= threshold
    assert 0 < int(keep.sum()) < len(keep)
    translated = method.C_s(0.5 * xt + 0.1)
    term = F.cross_entropy(translated[keep], pseudo[keep])
    got, share = self_label_loss(translated, head(xt), threshold)
    torch.testing.assert_close(got, term)
    assert share == pytest.approx(float(keep.float().mean()))
    # Before its share: no self-labelling.
    early = copy.deepcopy(data[5])
    early.step = 4
    losses, logs = method.losses(head, early)
    assert logs["self_label_applied"] == 0.0 and "self_label" not in logs
    base = value(losses["source_classifier"])
    assert base == pytest.approx(logs["source"] + logs["consistency"], rel=1e-5)
    # From its share on: C_s learns the confident pseudo-labels of the translated target images.
    losses, logs = method.losses(head, data[5])
    assert logs["self_label_applied"] == 1.0
    assert logs["self_label"] == pytest.approx(value(term), rel=1e-5)
    assert logs["self_label_share"] == pytest.approx(float(keep.float().mean()))
    assert value(losses["source_classifier"]) - base == pytest.approx(value(term), rel=1e-4)
    assert value(losses["head"]) == pytest.approx(logs["supervised"], rel=1e-6)  # the head learns none of it
    # A threshold no prediction reaches: no term.
    method.config.self_label_threshold = 1.0
    losses, logs = method.losses(head, data[5])
    assert logs["self_label_applied"] == 0.0 and logs["self_label_share"] == 0.0 and "self_label" not in logs
    assert value(losses["source_classifier"]) == pytest.approx(base, rel=1e-5)


def test_self_labelling_by_c_s_trains_the_head_and_none_never_labels():
    method, head, data = fixed(self_label="target", self_label_after=0.2, self_label_threshold=0.0)
    batch = data[2]
    xt = batch.target
    with torch.no_grad():
        pseudo = method.C_s(0.5 * xt + 0.1).argmax(1)
        term = F.cross_entropy(head(xt), pseudo)
    losses, logs = method.losses(head, batch)
    assert logs["self_label_applied"] == 1.0 and logs["self_label_share"] == 1.0
    assert logs["self_label"] == pytest.approx(value(term), rel=1e-5)
    assert value(losses["head"]) == pytest.approx(logs["supervised"] + value(term), rel=1e-5)
    assert value(losses["source_classifier"]) == pytest.approx(logs["source"] + logs["consistency"], rel=1e-5)
    early = copy.deepcopy(batch)
    early.step = 1
    assert method.losses(head, early)[1]["self_label_applied"] == 0.0
    none, head, data = fixed(self_label="none", self_label_after=0.0, self_label_threshold=0.0)
    logs = none.losses(head, data[9])[1]
    assert logs["self_label_applied"] == 0.0 and "self_label" not in logs


def test_the_labeller_runs_in_eval_mode_and_its_mode_is_restored():
    method, head, data = prepared(self_label_after=0.0, self_label_threshold=0.0)
    modes = []
    head.register_forward_pre_hook(lambda m, args: modes.append(m.training))
    head.train()
    method.train()
    method.losses(head, data[0])
    assert modes == [True, False]  # C_t(G_st(x_s)) in train mode, the labeller C_t(x_t) in eval mode
    assert head.training and method.C_s.training and method.G_ts.training


# --- the head, the predictor ------------------------------------------------------------------------------------------


def test_the_head_learns_from_g_st_images():
    method, head, data = prepared(self_label_after=1.0)
    method.G_st = Fn(torch.zeros_like)  # a generator that returns zeros
    inputs = []
    head.register_forward_pre_hook(lambda m, args: inputs.append(args[0].detach().clone()))
    batch = data[3]
    losses, logs = method.losses(head, batch)
    assert len(inputs) == 1 and torch.equal(inputs[0], torch.zeros_like(batch.source))
    with torch.no_grad():
        expected = F.cross_entropy(copy.deepcopy(head).train()(torch.zeros_like(batch.source)), batch.labels)
    assert value(losses["head"]) == pytest.approx(value(expected), rel=1e-5)
    # Trained by the loop, the head sees only G_st's zeros (no self-labelling here) and learns from them.
    method, head = method_of(self_label_after=1.0), TinyHead()
    with HeadTraining("sbadagan head", 10, "cpu", seed=0) as run:
        loop = AdaptationLoop(run, method, head, spec())
        loop.start(data[0])
        method.G_st = Fn(torch.zeros_like)
        inputs = []
        head.register_forward_pre_hook(lambda m, args: inputs.append(args[0].detach().clone()))
        before = params(head)
        for b in data[:3]:
            loop.step(b)
    assert len(inputs) == 3 and all(torch.equal(x, torch.zeros_like(batch.source)) for x in inputs)
    assert changed(before, head)


def trained_predictors(weight):
    """A method trained two steps at ``fusion_weight`` ``weight``: it, its head, the batches, and the loop's
    predictor and source predictor."""
    method, head, data = prepared(fusion_weight=weight)
    with HeadTraining("sbadagan head", 10, "cpu", seed=0) as run:
        loop = AdaptationLoop(run, method, head, spec())
        for b in data[:2]:
            loop.step(b)
        return method, head, data, loop.predictor(), loop.source_predictor()


@pytest.mark.parametrize("weight", [0.3, 0.0, 1.0])
def test_fused_predictor_matches_a_hand_computation(weight):
    method, head, data, net, _ = trained_predictors(weight)
    assert isinstance(net, FusedPredictor) and not net.training and not head.training
    x = data[5].target
    with torch.no_grad():
        out = net(x)
        p_t = F.softmax(head(x), 1)
        p_s = F.softmax(method.C_s(method.G_ts(x, torch.zeros(len(x), 4))), 1)
        expected = torch.log(weight * p_s + (1 - weight) * p_t)
    assert out.shape == (len(x), K) and torch.isfinite(out).all()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    assert torch.allclose(out.exp().sum(1), torch.ones(len(x)), atol=1e-5)


@pytest.mark.parametrize("weight", [0.3, 0.0, 1.0])
def test_source_predictor_is_the_fusion_from_the_source_side(weight):
    # On source images C_s reads the image and the head its translation G_st(x): the target-side predictor would
    # send a source image through G_ts, a target-to-source translator.
    method, head, data, target_net, net = trained_predictors(weight)
    assert not net.training and not head.training and not method.C_s.training
    x = data[5].source
    with torch.no_grad():
        out = net(x)
        p_s = F.softmax(method.C_s(x), 1)
        p_t = F.softmax(head(method.G_st(x, torch.zeros(len(x), 4))), 1)
        expected = torch.log(weight * p_s + (1 - weight) * p_t)
        assert not torch.allclose(out, target_net(x), atol=1e-3)  # not the target-side predictor
    assert out.shape == (len(x), K) and torch.isfinite(out).all()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)


# --- nets, sizes, randomness ------------------------------------------------------------------------------------------


def test_noise_generator_is_noise_conditioned_and_maps_tanh_into_the_value_range():
    torch.manual_seed(0)
    x = torch.randn(2, 3, 6, 10)
    g = NoiseGenerator(3, (6, 10), ngf=4, n_blocks=1, noise_dim=5, noise_channels=2)
    z = torch.randn(2, 5)
    y = g(x, z)
    assert y.shape == x.shape and y.abs().max() <= 1
    assert not torch.equal(y, g(x, 2 * z + 1))  # the noise matters
    torch.testing.assert_close(g(x), g(x, torch.zeros(2, 5)))  # no noise: its mean
    unit = copy.deepcopy(g)
    unit.value_range = (0.0, 1.0)
    torch.testing.assert_close(unit(x, z), (y + 1) / 2)
    free = NoiseGenerator(3, (6, 10), ngf=4, n_blocks=1, noise_dim=5, noise_channels=2, value_range=None)
    assert free(x, z).abs().max() > 0 and free.project is not None
    fixed_net = NoiseGenerator(3, (6, 10), ngf=4, n_blocks=0, noise_dim=0)
    assert fixed_net.project is None and torch.equal(fixed_net(x, None), fixed_net(x, torch.zeros(2, 0)))


def test_generator_has_the_released_models_parameter_count():
    # The released notebook's generator (MNIST, 1 channel, to MNIST-M, 3 channels, at 28 x 28) prints 696,083
    # trainable parameters. Ours maps a domain to one of the same channels: at one channel its output layer has
    # 2 x (64 + 1) parameters fewer; at three channels its first layer has 2 x 64 x 9 more.
    def count(net):
        return sum(p.numel() for p in net.parameters())

    assert count(NoiseGenerator(1, (28, 28))) == 696_083 - 2 * (64 + 1)
    assert count(NoiseGenerator(3, (28, 28))) == 696_083 + 2 * 64 * 9
    assert sum(b.numel() for n, b in NoiseGenerator(1, (28, 28)).named_buffers() if "running" in n) == 1_024


def test_image_sizes_and_channels_are_checked():
    assert discriminator_side(8, 1) == 2 and discriminator_side(28, 2) == 5 and discriminator_side(8, 2) < 1
    with pytest.raises(ValueError, match="n_layers_d 2"):
        method_of(n_layers_d=2).setup(TinyHead(), spec(), batches(1)[0])
    method_of(n_layers_d=2).setup(TinyHead(), spec(), batches(1, size=16)[0])
    b = batches(1)[0]
    b.target = torch.zeros(6, 3, 8, 8)
    with pytest.raises(ValueError, match="same channels"):
        method_of().setup(TinyHead(), spec(), b)


def test_the_same_batch_generator_gives_the_same_nets_and_losses_whatever_the_global_state():
    def run(global_seed):
        torch.manual_seed(0)
        method, head, data = method_of(pool_size=3), TinyHead(), batches(2)
        method.spec = spec()
        torch.manual_seed(global_seed)  # the nets' initialisation and the noise ignore the global generator
        method.setup(head, method.spec, data[0])
        _, logs = method.losses(head, data[1])
        return method, logs

    a, logs_a = run(1)
    b, logs_b = run(2)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    assert logs_a == logs_b


# --- options ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("options, key", [
    ({"ngf": 0}, "ngf"),
    ({"n_layers_d": 0}, "n_layers_d"),
    ({"noise_dim": -1}, "noise_dim"),
    ({"pool_size": -1}, "pool_size"),
    ({"noise_scale": -0.5}, "noise_scale"),
    ({"lr": 0.0}, "lr"),
    ({"source_lr": -1.0}, "source_lr"),
    ({"beta1": 1.5}, "beta1"),
    ({"weight_decay": -1e-5}, "weight_decay"),
    ({"consistency_weight": -1.0}, "consistency_weight"),
    ({"semantic_weight": -0.1}, "semantic_weight"),
    ({"self_label_weight": -1.0}, "self_label_weight"),
    ({"self_label_after": 1.5}, "self_label_after"),
    ({"self_label_threshold": -0.1}, "self_label_threshold"),
    ({"fusion_weight": 2.0}, "fusion_weight"),
    ({"self_label": "both"}, "self_label"),
    ({"norm": "group"}, "norm"),
    ({"gan_mode": "wgan"}, "gan_mode"),
    ({"source_optimizer": "rmsprop"}, "source_optimizer"),
])
def test_bad_options_are_refused_naming_the_value(options, key):
    with pytest.raises(RecipeError, match=key):
        build(SBADAGAN.Config, options, "task.adaptation")
    config = SBADAGAN.Config()
    for k, v in options.items():
        setattr(config, k, v)
    with pytest.raises(ValueError, match=key):
        config.check()
    with pytest.raises(ValueError, match=key):
        SBADAGAN(config)


def test_defaults_are_the_official_values():
    c = SBADAGAN.Config()
    assert (c.ngf, c.n_blocks, c.noise_dim, c.noise_channels, c.noise_scale) == (64, 4, 100, 5, 0.5)
    assert (c.ndf, c.n_layers_d, c.norm, c.gan_mode, c.pool_size) == (64, 2, "batch", "lsgan", 0)
    assert (c.lr, c.beta1, c.weight_decay, c.source_optimizer, c.source_lr) == (1e-4, 0.5, 2e-5, "official", 0.01)
    assert (c.gan_weight, c.generator_class_weight, c.consistency_weight, c.semantic_weight) == (1.0, 1.0, 1.0, 1.0)
    assert (c.reconstruction_weight, c.consistency_both) == (0.0, False)
    assert (c.self_label, c.self_label_weight, c.self_label_after, c.self_label_threshold) == ("source", 1.0, 0.5, 0.9)
    assert c.fusion_weight == 0.5


# --- training --------------------------------------------------------------------------------------------------------


def test_a_short_training_on_three_channel_images():
    torch.manual_seed(0)
    method = method_of(n_layers_d=2, pool_size=4, reconstruction_weight=1.0, self_label_threshold=0.0,
                       consistency_both=True)
    head = TinyHead(channels=3)
    data = batches(10, size=16, channels=3)
    for i, b in enumerate(data):
        b.epoch = 1 + i // 5
    with HeadTraining("sbadagan head", 10, "cpu", seed=0) as run:
        net, history = train_adapted_head(run, method, head, spec(), data)
    assert isinstance(net, FusedPredictor) and not net.training
    assert [h["epoch"] for h in history] == [1, 2]
    first, second = history
    expected = {"supervised", "source", "g_gan_st", "g_gan_ts", "consistency", "semantic", "reconstruction", "d",
                "d_t", "d_s", "self_label_applied", "self_label_share"}
    assert expected <= set(first) and "self_label" not in first
    assert "self_label" in second and second["self_label_applied"] == 1.0
    assert all(math.isfinite(v) for h in history for v in h.values())
    with torch.no_grad():
        out = net(data[0].target)
    assert out.shape == (6, K) and torch.isfinite(out).all()


def test_conformance_kit():
    from domadapt.testing import check_adaptation

    example = SBADAGAN.conformance_example()
    assert build(SBADAGAN.Config, example).ngf == 2
    with registry.temporary("adaptations", "sbada_test", SBADAGAN):
        result = check_adaptation("sbada_test")
    assert len(result.checked) >= 5, result
