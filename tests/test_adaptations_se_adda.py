"""The self-ensembling (``se``) and ADDA (``adda``) head adaptation methods (domadapt.adaptations.se / .adda): the
teacher's moving average, the confidence mask and class balance, the augmentation, ADDA's two stages and its frozen
source network, the options' errors, and short trainings on shifted domains."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from domadapt.adaptation import AdaptationLoop, HeadBatch, HeadSpec, train_adapted_head
from domadapt.adaptations.adda import ADDA, TargetNetwork, adversary
from domadapt.adaptations.se import SelfEnsembling, augment, robust_bce, self_ensembling_loss, warp
from domadapt.config import build
from domadapt.errors import RecipeError
from domadapt.head_training import HeadTraining

K = 4


class TinySE(nn.Module):
    """A small BatchNorm net split as features / classifier (SEClassifier's layout, fewer channels)."""

    def __init__(self, size: int = 16, classes: int = K):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.BatchNorm2d(4), nn.ReLU(), nn.MaxPool2d(2),
                                      nn.Conv2d(4, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(), nn.MaxPool2d(2))
        self.classifier = nn.Sequential(nn.Flatten(), nn.Dropout(0.5), nn.Linear(8 * (size // 4) ** 2, 16), nn.ReLU(),
                                        nn.Linear(16, classes))

    def forward(self, x):
        return self.classifier(self.features(x))


class TinyLeNet(nn.Module):
    """A small LeNet-like net without BatchNorm or dropout."""

    def __init__(self, size: int = 16, classes: int = K):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(1, 4, 5), nn.ReLU(), nn.MaxPool2d(2))
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(4 * ((size - 4) // 2) ** 2, 16), nn.ReLU(),
                                        nn.Linear(16, classes))

    def forward(self, x):
        return self.classifier(self.features(x))


def spec(value_range=(-1.0, 1.0), lr=1e-3) -> HeadSpec:
    return HeadSpec.cross_entropy(K, value_range=value_range, lr=lr)


def images(n: int, generator: torch.Generator, size: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """Synthetic digits: a bright square in one of K quadrants (the class) on a dark background, with noise."""
    y = torch.randint(0, K, (n,), generator=generator)
    x = torch.full((n, 1, size, size), -1.0)
    h = size // 2
    for i, c in enumerate(y.tolist()):
        r, q = divmod(c, 2)
        x[i, 0, r * h + 2:r * h + h - 2, q * h + 2:q * h + h - 2] = 1.0
    x = x + 0.1 * torch.randn(x.shape, generator=generator)
    return x, y


def batches(steps: int, n: int = 8, size: int = 16, shift=lambda x: x + 1.0, seed: int = 0):
    """``steps`` HeadBatches: labelled source images and unlabelled target images ``shift(source-like images)``."""
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        xs, ys = images(n, g, size)
        xt, _ = images(n, g, size)
        yield HeadBatch(xs, ys, shift(xt), step, steps, 1, g)


def state(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def start(run: HeadTraining, method, head, spec_, batch):
    """What train_adapted_head does before its first step."""
    AdaptationLoop(run, method, head, spec_).start(batch)


# --- self-ensembling ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ema_buffers", [False, True])
def test_se_teacher_starts_as_the_student_and_follows_its_moving_average(ema_buffers):
    torch.manual_seed(0)
    head = TinySE()
    method = SelfEnsembling(SelfEnsembling.Config(ema_buffers=ema_buffers))
    batch = next(batches(1))
    with HeadTraining("se head", 1, "cpu", seed=0) as run:
        start(run, method, head, spec(), batch)
        assert same(state(method.teacher), state(head))
        assert all(not p.requires_grad for p in method.teacher.parameters())
        teacher_before = [p.detach().clone() for p in method.teacher.parameters()]
        student_before = [p.detach().clone() for p in head.parameters()]
        head.train()
        method.train()
        losses, logs = method.losses(head, batch)
        assert set(losses) == {"head"} and set(logs) == {"supervised", "consistency", "mask_rate", "class_balance"}
        teacher_buffers = [b.detach().clone() for b in method.teacher.buffers()]  # after its own forward pass
        run.step_groups(losses, 1)
        method.after_step(head, batch)
    alpha = method.config.teacher_alpha
    student = list(head.parameters())
    assert not all(torch.equal(a, b) for a, b in zip(student_before, student))  # the student stepped
    for old, new, t in zip(teacher_before, student, method.teacher.parameters()):
        torch.testing.assert_close(t, alpha * old + (1 - alpha) * new.detach(), rtol=0, atol=1e-7)
    bn = [(n, b) for n, b in method.teacher.named_buffers() if n.endswith("running_mean")]
    assert bn
    student_buffers = dict(head.named_buffers())
    for (name, b), own in zip(method.teacher.named_buffers(), teacher_buffers):
        if not ema_buffers:
            assert torch.equal(b, own)  # the teacher's statistics are its own
        elif b.is_floating_point():
            torch.testing.assert_close(b, alpha * own + (1 - alpha) * student_buffers[name], rtol=0, atol=1e-7)
    # The teacher's statistics came from its own forward pass on the target (not the student's source batch).
    assert not torch.equal(dict(method.teacher.named_buffers())[bn[0][0]], student_buffers[bn[0][0]])


def test_se_confidence_mask_and_class_balance_match_a_hand_computation():
    g = torch.Generator().manual_seed(1)
    p_student = F.softmax(torch.randn(6, K, generator=g) * 3, dim=1)
    p_teacher = F.softmax(torch.randn(6, K, generator=g), dim=1)
    p_teacher[0] = torch.tensor([0.97, 0.01, 0.01, 0.01])  # one confident teacher prediction
    p_teacher[1] = torch.tensor([0.01, 0.99, 0.0, 0.0])
    thresh = 0.96837722
    mask = (p_teacher.max(1).values > thresh).float()
    assert mask.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    var = ((p_student - p_teacher) ** 2).mean(1)
    avg = p_student.mean(0)
    bal = -(1 / K * torch.log(avg + 1e-6) + (1 - 1 / K) * torch.log(1 - avg + 1e-6))
    balance = bal.mean() * K * mask.mean()
    unsup, parts = self_ensembling_loss(p_student, p_teacher, "var", thresh, 0.005)
    torch.testing.assert_close(parts["consistency"], (var * mask).mean())
    torch.testing.assert_close(parts["class_balance"], balance)
    torch.testing.assert_close(parts["mask_rate"], torch.tensor(2 / 6))
    torch.testing.assert_close(unsup, (var * mask).mean() + 0.005 * balance)
    bce = -(p_teacher * torch.log(p_student + 1e-6) + (1 - p_teacher) * torch.log(1 - p_student + 1e-6))
    torch.testing.assert_close(robust_bce(p_student, p_teacher), bce)
    _, parts = self_ensembling_loss(p_student, p_teacher, "bce", thresh, 0.005)
    torch.testing.assert_close(parts["consistency"], (bce.mean(1) * mask).mean())
    # A threshold of 1 masks every sample: no consistency and no class balance.
    unsup, parts = self_ensembling_loss(p_student, p_teacher, "var", 1.0, 0.005)
    assert float(unsup) == 0.0 and float(parts["consistency"]) == 0.0 and float(parts["mask_rate"]) == 0.0


def test_se_with_threshold_one_the_loss_is_the_supervised_loss():
    torch.manual_seed(0)
    head = TinyLeNet()
    method = SelfEnsembling(SelfEnsembling.Config(confidence_thresh=1.0))
    batch = next(batches(1))
    with HeadTraining("se head", 1, "cpu", seed=0) as run:
        start(run, method, head, spec(), batch)
        losses, logs = method.losses(head, batch)
    assert logs["consistency"] == 0.0 and logs["class_balance"] == 0.0 and logs["mask_rate"] == 0.0
    assert float(losses["head"].detach()) == pytest.approx(logs["supervised"])


def test_se_with_threshold_zero_every_target_sample_counts():
    torch.manual_seed(0)
    head = TinySE()
    method = SelfEnsembling(SelfEnsembling.Config(confidence_thresh=0.0))
    batch = next(batches(1))
    with HeadTraining("se head", 1, "cpu", seed=0) as run:
        start(run, method, head, spec(), batch)
        losses, logs = method.losses(head, batch)
    assert logs["mask_rate"] == 1.0 and logs["consistency"] > 0 and logs["class_balance"] > 0
    expected = logs["supervised"] + 3.0 * (logs["consistency"] + 0.005 * logs["class_balance"])
    assert float(losses["head"].detach()) == pytest.approx(expected, rel=1e-5)


def test_se_augmentation_without_perturbation_is_the_identity():
    x = torch.randn(3, 2, 9, 7)
    g = torch.Generator().manual_seed(0)
    assert torch.equal(augment(x, g, affine_std=0.0, xlat_range=0.0, noise_std=0.0), x)
    # The warp itself is the identity for the identity map, up to float rounding.
    torch.testing.assert_close(warp(x, torch.eye(2).repeat(3, 1, 1), torch.zeros(3, 2)), x, rtol=0, atol=1e-5)
    method = SelfEnsembling(SelfEnsembling.Config(augment=False))
    assert method.augment(x, g) is x


def test_se_a_one_pixel_translation_moves_the_content_right_and_down():
    x = torch.randn(2, 1, 8, 10)
    eye = torch.eye(2).repeat(2, 1, 1)
    right = warp(x, eye, torch.tensor([[1.0, 0.0]] * 2))  # +1 pixel in x: the content moves one pixel right
    torch.testing.assert_close(right[..., 1:], x[..., :-1], rtol=0, atol=1e-5)
    torch.testing.assert_close(right[..., 0], x[..., 0], rtol=0, atol=1e-5)  # the border pixels repeated
    down = warp(x, eye, torch.tensor([[0.0, 1.0]] * 2))
    torch.testing.assert_close(down[..., 1:, :], x[..., :-1, :], rtol=0, atol=1e-5)


def test_se_warp_matches_cv2_warp_affine_inside_the_image():
    cv2 = pytest.importorskip("cv2")
    import numpy as np
    h = w = 16
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                            indexing="ij")
    image = torch.sin(xx / 3) + torch.cos(yy / 4) + 0.05 * xx * yy / 16  # smooth, so interpolations agree
    matrix = torch.tensor([[1.08, -0.12], [0.09, 0.93]])
    shift = torch.tensor([1.3, -0.7])
    ours = warp(image[None, None], matrix[None], shift[None])[0, 0]
    centre = torch.tensor([(w - 1) / 2, (h - 1) / 2])
    m = torch.cat((matrix, (centre + shift - matrix @ centre)[:, None]), 1).numpy().astype(np.float32)
    theirs = torch.from_numpy(cv2.warpAffine(image.numpy(), m, (w, h), flags=cv2.INTER_LINEAR))  # input -> output
    inside = (slice(4, h - 4), slice(4, w - 4))
    torch.testing.assert_close(ours[inside], theirs[inside], rtol=0, atol=2e-2)


def test_se_augmentation_is_reproducible_from_the_generator_and_scales_its_noise():
    x = torch.randn(4, 1, 12, 12)
    a = augment(x, torch.Generator().manual_seed(3), noise_std=0.1)
    b = augment(x, torch.Generator().manual_seed(3), noise_std=0.1)
    assert torch.equal(a, b)
    g = torch.Generator().manual_seed(3)
    first, second = augment(x, g, noise_std=0.1), augment(x, g, noise_std=0.1)
    assert torch.equal(first, a) and not torch.equal(first, second)  # independent draws
    zeros = torch.zeros(1, 1, 128, 128)
    method = SelfEnsembling(SelfEnsembling.Config(affine_std=0.0, xlat_range=0.0, noise_std=0.1))
    method.spec = spec(value_range=(-1.0, 1.0))
    assert float(method.augment(zeros, torch.Generator().manual_seed(0)).std()) == pytest.approx(0.2, rel=0.05)
    method.spec = spec(value_range=None)
    assert float(method.augment(zeros, torch.Generator().manual_seed(0)).std()) == pytest.approx(0.1, rel=0.05)


def test_se_the_predictor_is_the_teacher_and_a_seed_reproduces_it():
    outs = []
    for _ in range(2):
        torch.manual_seed(0)
        head = TinySE()
        method = SelfEnsembling()
        with HeadTraining("se head", 3, "cpu", seed=0) as run:
            net, _ = train_adapted_head(run, method, head, spec(), batches(3))
        assert net is method.teacher and not net.training
        outs.append(net(next(batches(1)).target))
    assert torch.equal(outs[0], outs[1])


# --- ADDA --------------------------------------------------------------------------------------------------------


def _recorded_adda(method: ADDA, head: nn.Module, steps: int, shift=lambda x: x + 1.0, n: int = 8):
    """Train with ``method`` through train_adapted_head, recording the states before and after each step and the
    logs."""
    record: list[dict] = []
    losses, after = method.losses, method.after_step

    def parts():
        return {"head": state(head), "target": state(method.target), "adversary": state(method.adversary)}

    def recording_losses(head_, batch):
        before = parts()
        out = losses(head_, batch)
        record.append({"before": before, "switched": parts(), "logs": out[1]})
        return out

    def recording_after(head_, batch):
        after(head_, batch)
        record[-1]["after"] = parts()

    method.losses, method.after_step = recording_losses, recording_after
    with HeadTraining("adda head", steps, "cpu", seed=0) as run:
        net, _ = train_adapted_head(run, method, head, spec(), batches(steps, n=n, shift=shift))
    return net, record


def test_adda_stages_the_source_training_the_switch_and_the_frozen_source_network():
    torch.manual_seed(0)
    head = TinyLeNet()
    method = ADDA(ADDA.Config(pretrain=0.5, hidden=[16, 16]))
    net, record = _recorded_adda(method, head, 6)
    assert [r["logs"]["stage"] for r in record] == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    for r in record[:3]:  # stage 1: only the head learns
        assert not same(r["before"]["head"], r["after"]["head"])
        assert same(r["before"]["target"], r["after"]["target"])
        assert same(r["before"]["adversary"], r["after"]["adversary"])
    switch = record[3]
    assert not same(switch["before"]["target"], switch["before"]["head"])  # the setup copy of the untrained head
    assert same(switch["switched"]["target"], switch["before"]["head"])  # the trained source weights, copied
    for r in record[3:]:  # stage 2: the source network stays, the target encoder and the adversary learn
        assert same(r["before"]["head"], r["after"]["head"])
        assert not same(r["switched"]["target"], r["after"]["target"])
        assert not same(r["before"]["adversary"], r["after"]["adversary"])
        assert set(r["logs"]) == {"mapping", "adversary", "adversary_accuracy", "stage"}
    assert isinstance(net, TargetNetwork) and net.encoder is method.target and not net.training
    x = next(batches(1)).target
    torch.testing.assert_close(net(x), method.target.eval()(x))
    assert not torch.allclose(net(x), head.eval()(x))


def test_adda_adversary_has_the_official_layers_and_parameter_count():
    # erictzeng/adda's adversarial discriminator on LeNet's 10 logits: fc 500 - ReLU - fc 500 - ReLU - fc 2.
    net = adversary(10, [500, 500])
    assert [(m.in_features, m.out_features) for m in net if isinstance(m, nn.Linear)] == [(10, 500), (500, 500),
                                                                                        (500, 2)]
    assert sum(p.numel() for p in net.parameters()) == (10 * 500 + 500) + (500 * 500 + 500) + (500 * 2 + 2) == 257_002


def test_adda_adversary_loss_falls_on_separable_domains():
    torch.manual_seed(0)
    head = TinyLeNet()
    # The head's features (many numbers) tell the domains apart readily; the 4 logits of an untrained head barely.
    method = ADDA(ADDA.Config(pretrain=0.0, features="features", hidden=[32, 32], lr=1e-3))
    _, record = _recorded_adda(method, head, 20, shift=lambda x: x + 1.0, n=16)
    adversary = [r["logs"]["adversary"] for r in record]
    assert sum(adversary[-4:]) / 4 < sum(adversary[:4]) / 4 - 0.1
    assert sum(r["logs"]["adversary_accuracy"] for r in record[-4:]) / 4 > 0.8


def test_adda_the_features_variant_with_a_batchnorm_head():
    torch.manual_seed(0)
    head = TinySE()
    method = ADDA(ADDA.Config(features="features", hidden=[16], pretrain=0.5))
    assert method.needs_features and not ADDA().needs_features
    net, record = _recorded_adda(method, head, 4)
    assert isinstance(method.target, nn.Sequential) and len(method.target) == len(head.features)
    # The trained source encoder's parameters, copied (its BatchNorm statistics then moved on the target batch).
    source_features = {k[len("features."):]: v for k, v in record[2]["before"]["head"].items()
                       if k.startswith("features.")}
    target = record[2]["switched"]["target"]
    assert target.keys() == source_features.keys()
    assert all(torch.equal(target[k], source_features[k]) for k in target if "running" not in k and "num_b" not in k)
    assert not torch.equal(target["1.running_mean"], source_features["1.running_mean"])
    for r in record[2:]:
        assert same(r["before"]["head"], r["after"]["head"])  # BatchNorm statistics included: eval mode
        assert not same(r["switched"]["target"], r["after"]["target"])
    x = next(batches(1)).target
    assert isinstance(net, TargetNetwork) and net.classifier is head.classifier and not net.training
    out = net(x)
    assert out.shape == (x.shape[0], K)
    torch.testing.assert_close(out, head.classifier.eval()(method.target.eval()(x)))


def test_adda_pretrain_one_scores_the_head():
    torch.manual_seed(0)
    head = TinyLeNet()
    method = ADDA(ADDA.Config(pretrain=1.0, hidden=[8]))
    net, record = _recorded_adda(method, head, 3)
    assert net is head and all(r["logs"]["stage"] == 1.0 for r in record)


# --- options ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls, options, shown", [
    (ADDA, {"pretrain": 1.5}, "1.5"),
    (ADDA, {"pretrain": -0.1}, "-0.1"),
    (ADDA, {"hidden": []}, "[]"),
    (ADDA, {"hidden": [500, -2]}, "-2"),
    (ADDA, {"features": "pixels"}, "pixels"),
    (ADDA, {"beta1": 1.0}, "1.0"),
    (SelfEnsembling, {"loss": "mse"}, "mse"),
    (SelfEnsembling, {"teacher_alpha": 1.2}, "1.2"),
    (SelfEnsembling, {"confidence_thresh": -1.0}, "-1.0"),
])
def test_bad_options_raise_value_errors_naming_the_value(cls, options, shown):
    with pytest.raises(ValueError, match=shown.replace("[", r"\[").replace("]", r"\]")):
        cls.Config(**options).check()
    with pytest.raises(ValueError, match=shown.replace("[", r"\[").replace("]", r"\]")):
        cls(cls.Config(**options))
    with pytest.raises(RecipeError):
        build(cls.Config, options, "task.adaptation")


def test_defaults_and_conformance_examples_build():
    se = build(SelfEnsembling.Config, SelfEnsembling.conformance_example())
    assert (se.teacher_alpha, se.unsup_weight, se.confidence_thresh, se.loss, se.cls_balance) == (
        0.99, 3.0, 0.96837722, "var", 0.005)
    assert (se.affine_std, se.xlat_range, se.hflip, se.noise_std, se.ema_buffers, se.augment) == (
        0.1, 2.0, False, 0.1, False, True)
    adda = build(ADDA.Config, {})
    assert (adda.pretrain, adda.features, adda.hidden, adda.leaky, adda.adversary_weight_decay, adda.lr,
            adda.beta1) == (0.5, "logits", [500, 500], False, 0.0, 2e-4, 0.5)
    assert build(ADDA.Config, ADDA.conformance_example()).hidden == [8]


# --- short trainings ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [
    lambda: SelfEnsembling(),
    lambda: SelfEnsembling(SelfEnsembling.Config(loss="bce", hflip=True, ema_buffers=True, confidence_thresh=0.5)),
    lambda: ADDA(ADDA.Config(hidden=[32, 32])),
    lambda: ADDA(ADDA.Config(hidden=[32], features="features", leaky=True)),
])
@pytest.mark.parametrize("net", [TinyLeNet, TinySE])
def test_methods_train_on_a_shifted_and_rescaled_target(make, net):
    torch.manual_seed(0)
    head = net()
    method = make()
    steps = 24
    with HeadTraining("adapted head", steps, "cpu", seed=0) as run:
        predictor, _ = train_adapted_head(run, method, head, spec(),
                                       batches(steps, n=16, shift=lambda x: 0.5 * x + 0.3))
    x, _ = images(10, torch.Generator().manual_seed(9))
    with torch.no_grad():
        out = predictor(0.5 * x + 0.3)
    assert out.shape == (10, K) and torch.isfinite(out).all()
    assert not predictor.training
    copy.deepcopy(method.state_dict())  # the method's networks are in its state_dict


def test_se_horizontal_flips_mirror_about_the_centre():
    x = torch.randn(16, 1, 6, 7)
    out = augment(x, torch.Generator().manual_seed(0), affine_std=0.0, xlat_range=0.0, hflip=True)
    flipped = [bool(torch.allclose(o, i.flip(-1), atol=1e-5)) for o, i in zip(out, x)]
    kept = [bool(torch.allclose(o, i, atol=1e-5)) for o, i in zip(out, x)]
    assert all(f != k for f, k in zip(flipped, kept)) and any(flipped) and any(kept)


@pytest.mark.parametrize("name", ["se", "lenet"])
def test_the_digits_classifiers_adapt_with_both_methods(name):
    nets = pytest.importorskip("domadapt_digits.nets")
    for method in (SelfEnsembling(), ADDA(ADDA.Config(features="features", hidden=[16])), ADDA()):
        torch.manual_seed(0)
        head = nets.create_classifier(name, in_channels=1, num_classes=K, image_size=32)
        with HeadTraining("digits head", 2, "cpu", seed=0) as run:
            predictor, _ = train_adapted_head(run, method, head, spec(), batches(2, n=4, size=32))
        with torch.no_grad():
            assert predictor(torch.zeros(3, 1, 32, 32)).shape == (3, K)
