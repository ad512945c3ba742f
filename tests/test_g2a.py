"""Generate to Adapt (``g2a``, domadapt.adaptations.g2a): the generator's and the discriminator's shapes, each group's
loss moving only its own group, hand checks of the terms, the options' errors, a short training and the
conformance kit."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from domadapt import registry
from domadapt.adaptation import AdaptationLoop, HeadBatch, HeadSpec, train_adapted_head
from domadapt.adaptations.g2a import G2A, Discriminator, Generator, generator_side
from domadapt.config import build
from domadapt.errors import RecipeError
from domadapt.head_training import HeadTraining

K = 3
SMALL = {"nz": 8, "ngf": 4, "ndf": 4}


class TinySE(nn.Module):
    """SEClassifier's layout (features: conv trunk to H/4 x W/4; classifier: flatten, dropout, fc, ReLU, fc),
    fewer channels."""

    def __init__(self, channels: int = 1, size: tuple[int, int] = (16, 16), classes: int = K):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(channels, 4, 3, padding=1), nn.BatchNorm2d(4), nn.ReLU(),
                                      nn.MaxPool2d(2), nn.Conv2d(4, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(),
                                      nn.MaxPool2d(2))
        flat = 8 * (size[0] // 4) * (size[1] // 4)
        self.classifier = nn.Sequential(nn.Flatten(), nn.Dropout(0.5), nn.Linear(flat, 16), nn.ReLU(),
                                        nn.Linear(16, classes))

    def forward(self, x):
        return self.classifier(self.features(x))


def spec(value_range=(-1.0, 1.0), lr=1e-3) -> HeadSpec:
    return HeadSpec.cross_entropy(K, value_range=value_range, lr=lr)


def images(n: int, g: torch.Generator, channels: int = 1, size: tuple[int, int] = (16, 16)):
    """A bright block in one of K places (the class) on a dark background, with noise, in [-1, 1]-ish."""
    h, w = size
    y = torch.randint(0, K, (n,), generator=g)
    x = torch.full((n, channels, h, w), -1.0)
    for i, c in enumerate(y.tolist()):
        x[i, :, :, c * w // K:(c + 1) * w // K] = 1.0
    return x + 0.1 * torch.randn(x.shape, generator=g), y


def batches(steps: int, n: int = 6, m: int = 5, channels: int = 1, size=(16, 16), seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        xs, ys = images(n, g, channels, size)
        xt, _ = images(m, g, channels, size)
        yield HeadBatch(xs, ys, 0.5 * xt + 0.3, step, steps, 1, g)


def start(run: HeadTraining, method, head, spec_, batch):
    """What train_adapted_head does before its first step."""
    AdaptationLoop(run, method, head, spec_).start(batch)


def params(module: nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def changed(before: list[torch.Tensor], module: nn.Module) -> bool:
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters()))


# --- networks ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("channels,size", [(1, (8, 8)), (1, (28, 28)), (1, (32, 32)), (3, (32, 32)), (1, (20, 12))])
def test_generator_and_discriminator_fit_the_inputs(channels, size):
    torch.manual_seed(0)
    head = TinySE(channels, size)
    method = G2A(G2A.Config(**SMALL))
    batch = next(batches(1, channels=channels, size=size))
    method.spec = spec()
    method.setup(head, spec(), batch)
    e = head.features(batch.source)
    code = method.codes(e, batch.labels, torch.randn(len(e), SMALL["nz"]))
    assert code.shape == (len(e), K + 1 + e[0].numel() + SMALL["nz"])
    assert torch.equal(code[:, :K + 1], F.one_hot(batch.labels, K + 1).float())
    out = method.generator(code)
    assert out.shape == (len(e), channels, *size)
    assert out.abs().max() <= 1.0  # tanh
    for x in (out, method.real_images(batch.source)):
        real_fake, classes = method.discriminator(x)
        assert real_fake.shape == (len(x),) and classes.shape == (len(x), K)
    assert method.generator.side == generator_side(*size) == (8 if max(size) <= 8 else 32)


def test_the_networks_on_32x32_follow_the_official_layout():
    g = Generator(10, 3, (32, 32), ngf=64)
    convs = [m for m in g.main if isinstance(m, nn.ConvTranspose2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride, c.padding) for c in convs] == [
        (10, 512, (2, 2), (1, 1), (0, 0)), (512, 256, (4, 4), (2, 2), (1, 1)), (256, 128, (4, 4), (2, 2), (1, 1)),
        (128, 64, (4, 4), (2, 2), (1, 1)), (64, 3, (4, 4), (2, 2), (1, 1))]
    assert all(c.bias is None for c in convs) and isinstance(g.main[-1], nn.Tanh)
    assert sum(isinstance(m, nn.BatchNorm2d) for m in g.main) == 4
    d = Discriminator(3, (32, 32), 10, ndf=64)
    assert [m.out_channels for m in d.features if isinstance(m, nn.Conv2d)] == [64, 128, 256, 128]
    assert sum(isinstance(m, nn.MaxPool2d) for m in d.features) == 3
    assert d.real_fake.in_features == d.classes.in_features == 128 and d.classes.out_features == 10
    assert d.features(torch.zeros(2, 3, 32, 32)).shape == (2, 128, 1, 1)


def test_the_networks_have_the_official_parameter_counts():
    # The official main.py's defaults (nz 512, ngf 64, ndf 64) and its models.py at 32 x 32 with 10 classes: the
    # generator reads [embedding 2 * ndf = 128, one-hot of K + 1 = 11, noise 512], bias-free transposed convolutions
    # 651 -> 512 (2 x 2), 512 -> 256 -> 128 -> 64 -> 3 (4 x 4) and batch norms on the first four; the discriminator
    # has 3 x 3 convolutions 3 -> 64 -> 128 -> 256 -> 128 with biases and batch norms, and heads 128 -> 10, 128 -> 1.
    def count(net):
        return sum(p.numel() for p in net.parameters())

    transposed = [(651, 512, 4), (512, 256, 16), (256, 128, 16), (128, 64, 16), (64, 3, 16)]
    generator = sum(i * o * k for i, o, k in transposed) + 2 * (512 + 256 + 128 + 64)
    convs = [(3, 64), (64, 128), (128, 256), (256, 128)]
    discriminator = sum(i * o * 9 + o + 2 * o for i, o in convs) + (128 * 10 + 10) + (128 + 1)
    assert (generator, discriminator) == (4_090_752, 668_427)
    assert count(Generator(512 + 128 + 11, 3, (32, 32), ngf=64)) == generator
    assert count(Discriminator(3, (32, 32), 10, ndf=64)) == discriminator


def test_real_images_are_mapped_to_the_generators_range():
    method = G2A(G2A.Config(**SMALL))
    method.spec = spec(value_range=(0.0, 1.0))
    torch.testing.assert_close(method.real_images(torch.tensor([0.0, 0.5, 1.0])), torch.tensor([-1.0, 0.0, 1.0]))
    method.spec = spec(value_range=None)
    x = torch.randn(4) * 5
    assert torch.equal(method.real_images(x), x)
    head = TinySE()
    method.setup(head, spec(value_range=None), next(batches(1)))
    assert not isinstance(method.generator.main[-1], nn.Tanh)  # encodings of unknown range: a linear output


# --- losses ------------------------------------------------------------------------------------------------------


def _one_step(only: list[str] | None, config=None):
    """A fresh head and method from seed 0, one losses call and one step_groups of the groups ``only`` (all
    three: None); returns the head, the method and their parameters before."""
    torch.manual_seed(0)
    head = TinySE()
    method = G2A(config or G2A.Config(**SMALL))
    batch = next(batches(1))
    with HeadTraining("g2a head", 1, "cpu", seed=0) as run:
        start(run, method, head, spec(), batch)
        before = {"head": params(head), "generator": params(method.generator),
                  "discriminator": params(method.discriminator)}
        head.train()
        method.train()
        losses, logs = method.losses(head, batch)
        assert set(losses) == {"head", "generator", "discriminator"}
        assert set(logs) == {"supervised", "d_real_fake", "d_class", "g_loss", "f_adv"}
        run.step_groups(losses if only is None else {k: losses[k] for k in only}, 1)
    return head, method, before


def test_each_groups_loss_moves_only_its_own_group():
    modules = lambda head, method: {"head": head, "generator": method.generator,  # noqa: E731
                                    "discriminator": method.discriminator}
    head_all, method_all, _ = _one_step(None)
    for group in ("head", "generator", "discriminator"):
        head, method, before = _one_step([group])
        for name, module in modules(head, method).items():
            assert changed(before[name], module) == (name == group), (group, name)
        # The update of the group in the joint step is the update from its own loss alone.
        own = modules(head, method)[group]
        joint = modules(head_all, method_all)[group]
        assert all(torch.equal(a, b) for a, b in zip(own.parameters(), joint.parameters())), group


def test_the_discriminators_loss_reads_the_generations_detached_and_c_gets_only_the_supervised_gradient():
    torch.manual_seed(0)
    head = TinySE()
    method = G2A(G2A.Config(**SMALL))
    batch = next(batches(1))
    method.spec = spec()
    method.setup(head, spec(), batch)
    torch.manual_seed(1)
    losses, logs = method.losses(head, batch)
    others = list(head.parameters()) + list(method.generator.parameters())
    assert all(g is None for g in torch.autograd.grad(losses["discriminator"], others, allow_unused=True,
                                                      retain_graph=True))
    # The generator's loss reaches the generator; the head's adversarial terms reach the features, not C.
    assert all(g is not None for g in torch.autograd.grad(losses["generator"], list(method.generator.parameters()),
                                                          retain_graph=True))
    classifier = list(head.classifier.parameters())
    features = list(head.features.parameters())
    g_head = torch.autograd.grad(losses["head"], classifier + features, retain_graph=True)
    # Recompute the supervised loss under the same dropout mask: C's gradient is the supervised loss's alone.
    torch.manual_seed(1)
    supervised = F.cross_entropy(head(batch.source), batch.labels)
    assert float(supervised.detach()) == pytest.approx(logs["supervised"], abs=1e-6)
    g_sup = torch.autograd.grad(supervised, classifier + features)
    for a, b in zip(g_head[:len(classifier)], g_sup[:len(classifier)]):
        torch.testing.assert_close(a, b)
    assert any(not torch.allclose(a, b) for a, b in zip(g_head[len(classifier):], g_sup[len(classifier):]))


def test_the_terms_match_a_hand_computation():
    torch.manual_seed(0)
    head = TinySE()
    c = G2A.Config(**SMALL, adv_weight=0.2, alpha=0.5)
    method = G2A(c)
    batch = next(batches(1))
    method.spec = spec()
    method.setup(head, spec(), batch)
    state = batch.generator.get_state()
    _, logs = method.losses(head, batch)
    # Again by hand, with the official Sigmoid + BCELoss, the same noise (source's then target's, one draw).
    batch.generator.set_state(state)
    bce = nn.BCELoss()
    xs, ys, xt = batch.source, batch.labels, batch.target
    n, m = len(xs), len(xt)
    noise = torch.randn((n + m, c.nz), generator=batch.generator)
    with torch.no_grad():
        es, et = head.features(xs).flatten(1), head.features(xt).flatten(1)
        onehot_s = torch.zeros(n, K + 1)
        onehot_s[torch.arange(n), ys] = 1.0
        onehot_t = torch.zeros(m, K + 1)
        onehot_t[:, K] = 1.0
        gs = method.generator(torch.cat((onehot_s, es, noise[:n]), 1))
        gt = method.generator(torch.cat((onehot_t, et, noise[n:]), 1))
        d = method.discriminator
        (rs, rc), (fs, fc), (ft, _) = d(xs), d(gs), d(gt)
        real_fake = (bce(torch.sigmoid(rs), torch.ones(n)) + bce(torch.sigmoid(fs), torch.zeros(n))
                     + bce(torch.sigmoid(ft), torch.zeros(m)))
        g_class = F.cross_entropy(fc, ys)
        g_loss = g_class + bce(torch.sigmoid(fs), torch.ones(n))
        f_adv = 0.2 * g_class + 0.2 * 0.5 * bce(torch.sigmoid(ft), torch.ones(m))
    assert logs["d_real_fake"] == pytest.approx(float(real_fake), rel=1e-5)
    assert logs["d_class"] == pytest.approx(float(F.cross_entropy(rc, ys)), rel=1e-5)
    assert logs["g_loss"] == pytest.approx(float(g_loss), rel=1e-5)
    assert logs["f_adv"] == pytest.approx(float(f_adv), rel=1e-5)


def test_groups_schedule_and_state():
    head = TinySE()
    method = G2A(G2A.Config(**SMALL, lrd=0.01))
    batch = next(batches(100))  # a batch of a 100-step training
    method.spec = spec()
    method.setup(head, spec(), batch)
    groups = method.groups(head)
    assert set(groups) == {"head", "generator", "discriminator"}
    assert groups["head"].lr == 1e-3  # the task's optimiser by default
    for name in ("generator", "discriminator"):
        assert (groups[name].kind, groups[name].lr, groups[name].betas) == ("adam", 5e-4, (0.8, 0.999))
    official = G2A(G2A.Config(**SMALL, head_optimizer="official"))
    official.spec = spec()
    official.setup(head, spec(), batch)
    assert (official.groups(head)["head"].lr, official.groups(head)["head"].betas) == (5e-4, (0.8, 0.999))
    assert method.lr_factor(0.0) == 1.0
    assert method.lr_factor(0.5) == pytest.approx(1 / 1.5)  # step 50 of 100: 1 / (1 + 50 lrd)
    assert G2A(G2A.Config(lrd=0)).lr_factor(0.7) == 1.0
    assert {k.split(".")[0] for k in method.state_dict()} == {"generator", "discriminator"}


def test_a_step_under_bfloat16_autocast_on_a_resized_size():
    torch.manual_seed(0)
    head = TinySE(1, (20, 12))
    method = G2A(G2A.Config(**SMALL))
    batch = next(batches(1, size=(20, 12)))
    with HeadTraining("g2a head", 1, "cpu", seed=0) as run:
        start(run, method, head, spec(), batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            losses, logs = method.losses(head, batch)
        run.step_groups(losses, 1)
    assert all(v == v for v in logs.values())


# --- options -----------------------------------------------------------------------------------------------------


def test_defaults_are_the_official_values():
    c = G2A.Config()
    assert (c.adv_weight, c.alpha, c.nz, c.ngf, c.ndf, c.lr, c.beta1, c.lrd, c.head_optimizer) == (
        0.1, 0.3, 512, 64, 64, 5e-4, 0.8, 1e-4, "task")


@pytest.mark.parametrize("name,value", [("adv_weight", -0.1), ("alpha", "x"), ("nz", 0), ("ngf", True),
                                        ("ndf", 1.5), ("lr", 0.0), ("beta1", 1.0), ("lrd", -1.0),
                                        ("head_optimizer", "sgd")])
def test_bad_options_are_refused_naming_the_value(name, value):
    with pytest.raises(ValueError, match=name):
        G2A(G2A.Config(**{name: value}))


def test_a_recipe_error_names_the_key():
    with pytest.raises(RecipeError, match="head_optimizer"):
        build(G2A.Config, {"head_optimizer": "sgd"}, "task.adaptation")
    with pytest.raises(RecipeError):
        build(G2A.Config, {"nz": 0}, "task.adaptation")


# --- training ----------------------------------------------------------------------------------------------------


def test_a_short_training_on_32x32_digits_like_images():
    torch.manual_seed(0)
    head = TinySE(1, (32, 32))
    steps = 12
    method = G2A(G2A.Config(nz=16, ngf=8, ndf=8))
    with HeadTraining("g2a head", steps, "cpu", seed=0) as run:
        net, history = train_adapted_head(run, method, head, spec(lr=3e-3),
                                          batches(steps, n=16, m=16, size=(32, 32)))
    assert net is head and not net.training
    assert [h["epoch"] for h in history] == [1]
    assert set(history[0]) == {"epoch", "supervised", "d_real_fake", "d_class", "g_loss", "f_adv"}
    assert all(v == v and abs(v) < 1e6 for v in history[0].values())
    xs, ys = images(64, torch.Generator().manual_seed(5), 1, (32, 32))
    with torch.no_grad():
        accuracy = (net(xs).argmax(1) == ys).float().mean()
    assert accuracy > 0.6


def test_the_digits_se_classifier_trains():
    nets = pytest.importorskip("domadapt_digits.nets")
    torch.manual_seed(0)
    head = nets.create_classifier("se", in_channels=1, num_classes=K, image_size=32)
    with HeadTraining("g2a digits head", 2, "cpu", seed=0) as run:
        net, history = train_adapted_head(run, G2A(G2A.Config(nz=8, ngf=4, ndf=4)), head, spec(),
                                          batches(2, n=4, m=4, size=(32, 32)))
    with torch.no_grad():
        assert net(torch.zeros(3, 1, 32, 32)).shape == (3, K)


def test_conformance_kit():
    from domadapt.testing import check_adaptation

    assert G2A.conformance_example() == SMALL
    with registry.temporary("adaptations", "g2a_test", G2A):
        result = check_adaptation("g2a_test")
    assert len(result.checked) >= 5, result  # check_adaptation raises ConformanceError on a failed contract


def test_a_checkpoint_round_trip_keeps_the_networks():
    torch.manual_seed(0)
    head = TinySE()
    method = G2A(G2A.Config(**SMALL))
    method.spec = spec()
    method.setup(head, spec(), next(batches(1)))
    again = G2A(G2A.Config(**SMALL))
    again.spec = spec()
    again.setup(copy.deepcopy(head), spec(), next(batches(1)))
    again.load_state_dict(method.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(method.state_dict().values(), again.state_dict().values()))
