"""Tests of the constraint losses (domadapt.losses), the image pool, and the MDI context that feeds them.

Losses only read attributes of their context, so most tests hand them a ``types.SimpleNamespace`` holding tiny
tensors with known values and compare the result against a value computed by hand.
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from skimage.metrics import structural_similarity
from torch import nn

from domadapt import registry
from domadapt.losses.adversarial import AdversarialLoss, gan_loss
from domadapt.losses.cycle import CycleLoss
from domadapt.losses.domain import DomainLoss
from domadapt.losses.identity import IdentityLoss
from domadapt.losses.ssim_disc import SSIMDiscLoss, ssim, ssim_map
from domadapt.losses.triplet_divs import TripletDivsLoss, triplet_hinge
from domadapt.methods.cyclegan import CycleGANMethod
from domadapt.methods.mdi import MDIMethod
from domadapt.losses.pool import ImagePool

EPS = 1e-6  # the eps of torch.nn.functional.pairwise_distance


def ctx(**tensors):
    return types.SimpleNamespace(**tensors)


def t(values):
    """A (N, 1, 2, 2) tensor from nested lists [[a, b, c, d], ...] (one flat list of 4 per sample)."""
    return torch.tensor(values, dtype=torch.float32).reshape(len(values), 1, 2, 2)


# --------------------------------------------------------------------------------------------- L1 losses


# Two samples of four pixels each; the L1 means are picked so that every direction gives a different number.
REF_A = t([[0, 0, 0, 0], [1, 1, 1, 1]])
OUT_A = t([[1, 0, 0, 0], [1, 1, 1, 3]])  # |diff| sums to 1 + 2 = 3 over 8 pixels -> 0.375
REF_B = t([[0.5, 0.5, 0.5, 0.5], [0, 0, 0, 0]])
OUT_B = t([[0.5, 0.5, 0.5, 0.5], [-1, 1, -1, 3]])  # |diff| sums to 6 over 8 pixels -> 0.75 (not the MSE)


def test_cycle_loss_is_mean_l1_of_the_round_trip():
    out = CycleLoss()(ctx(x_a=REF_A, x_aba=OUT_A, x_b=REF_B, x_bab=OUT_B))
    assert set(out) == {"A", "B"}
    assert out["A"].item() == pytest.approx(3 / 8)
    assert out["B"].item() == pytest.approx(6 / 8)


def test_identity_loss_is_mean_l1_of_the_identity_output():
    out = IdentityLoss()(ctx(x_a=REF_A, x_aa=OUT_A, x_b=REF_B, x_bb=OUT_B))
    assert out["A"].item() == pytest.approx(0.375)
    assert out["B"].item() == pytest.approx(0.75)
    # Swapping the directions swaps the terms: each direction reads its own domain's tensors only.
    out = IdentityLoss()(ctx(x_a=REF_B, x_aa=OUT_B, x_b=REF_A, x_bb=OUT_A))
    assert out["A"].item() == pytest.approx(0.75)
    assert out["B"].item() == pytest.approx(0.375)


def test_domain_loss_is_mean_l1_between_invariant_images():
    out = DomainLoss()(ctx(y_a=REF_A, y_ab=OUT_A, y_b=REF_B, y_ba=OUT_B))
    assert out["A"].item() == pytest.approx(0.375)
    assert out["B"].item() == pytest.approx(0.75)
    zero = DomainLoss()(ctx(y_a=REF_A, y_ab=REF_A.clone(), y_b=OUT_B, y_ba=OUT_B.clone()))
    assert zero["A"].item() == 0.0 and zero["B"].item() == 0.0


# --------------------------------------------------------------------------------------------- SSIM


def _skimage_ssim(x: np.ndarray, y: np.ndarray) -> float:
    return structural_similarity(x, y, win_size=3, gaussian_weights=False, use_sample_covariance=False,
                                 data_range=1.0)


def _pair(seed: int, shape: tuple[int, int], kind: str) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(seed)
    if kind == "unit":
        return g.random(shape), g.random(shape)
    # Non-negative and unbounded, like invariant images relu(whiten(.)); y is correlated with x.
    x = np.maximum(g.standard_normal(shape), 0) * 1.5
    y = np.maximum(0.6 * x + g.standard_normal(shape), 0)
    return x, y


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("shape", [(16, 16), (9, 13)])
@pytest.mark.parametrize("kind", ["unit", "nonneg"])
def test_ssim_matches_scikit_image(seed, shape, kind):
    x, y = _pair(seed, shape, kind)
    expected = _skimage_ssim(x, y)
    xt, yt = (torch.from_numpy(v)[None, None] for v in (x, y))
    assert ssim(xt, yt).item() == pytest.approx(expected, abs=1e-5)
    assert ssim_map(xt, yt).shape == (1, 1, shape[0] - 2, shape[1] - 2)


def test_ssim_of_a_batch_is_the_mean_over_samples():
    pairs = [_pair(s, (10, 12), "unit") for s in (3, 4)]
    expected = np.mean([_skimage_ssim(x, y) for x, y in pairs])  # same map size, so the means agree
    xt = torch.stack([torch.from_numpy(x)[None] for x, _ in pairs])
    yt = torch.stack([torch.from_numpy(y)[None] for _, y in pairs])
    assert ssim(xt, yt).item() == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize("seed", [0, 5])
def test_ssim_disc_loss_is_half_one_minus_mssim_per_direction(seed):
    xa, xab = _pair(seed, (16, 16), "nonneg")
    xb, xba = _pair(seed + 100, (9, 13), "unit")
    c = ctx(y_a=torch.from_numpy(xa)[None, None], y_ab=torch.from_numpy(xab)[None, None],
            y_b=torch.from_numpy(xb)[None, None], y_ba=torch.from_numpy(xba)[None, None])
    out = SSIMDiscLoss()(c)
    assert out["A"].item() == pytest.approx((1 - _skimage_ssim(xa, xab)) / 2, abs=1e-5)
    assert out["B"].item() == pytest.approx((1 - _skimage_ssim(xb, xba)) / 2, abs=1e-5)


def test_ssim_disc_loss_hand_computed_cases():
    loss = SSIMDiscLoss()
    const = torch.full((1, 1, 5, 5), 0.3)
    x = torch.rand(2, 1, 6, 7, generator=torch.Generator().manual_seed(0))
    out = loss(ctx(y_a=const, y_ab=const.clone(), y_b=x, y_ba=x.clone()))
    # A constant image against itself: mu_x = mu_y, zero (co)variances, so SSIM = 1 exactly and the loss is 0.
    assert out["A"].item() == pytest.approx(0.0, abs=1e-7)
    assert out["B"].item() == pytest.approx(0.0, abs=1e-6)
    # Two constants c, d: SSIM = (2cd + C1) / (c^2 + d^2 + C1) everywhere (the C2 factors cancel). Binary fractions
    # keep the float32 window statistics exact, so the variances are exactly 0.
    c1 = 0.01 ** 2
    expected_ssim = (2 * 0.25 * 0.5 + c1) / (0.25 ** 2 + 0.5 ** 2 + c1)
    quarter, half = torch.full((1, 1, 5, 5), 0.25), torch.full((1, 1, 5, 5), 0.5)
    out = loss(ctx(y_a=quarter, y_ab=half, y_b=const, y_ba=const))
    assert out["A"].item() == pytest.approx((1 - expected_ssim) / 2, rel=1e-5)  # about 0.09997
    assert out["B"].item() == pytest.approx(0.0, abs=1e-7)


# --------------------------------------------------------------------------------------------- triplet


def _dist(a: list[float], b: list[float]) -> float:
    """pairwise_distance by hand: ||a - b + eps||_2."""
    return math.sqrt(sum((x - y + EPS) ** 2 for x, y in zip(a, b)))


def test_triplet_sample_distance_hand_computed():
    anchor = [[0, 0, 0, 0], [0, 0, 0, 0]]
    positive = [[0.5, 0.5, 0.5, 0.5], [3, 4, 0, 0]]  # norms 1 and 5
    negative = [[1.5, 1.5, 1.5, 1.5], [0, 1, 0, 0]]  # norms 3 and 1
    # Sample 0: 1 - 3 + 1 = -1 -> inactive hinge; sample 1: 5 - 1 + 1 = 5 -> active.
    hinges = [max(_dist(a, p) - _dist(a, n) + 1.0, 0.0) for a, p, n in zip(anchor, positive, negative)]
    assert hinges[0] == 0.0 and hinges[1] == pytest.approx(5.0, abs=1e-5)
    expected = sum(hinges) / 2
    got = triplet_hinge(t(anchor), t(positive), t(negative), margin=1.0, distance="sample")
    assert got.item() == pytest.approx(expected, abs=1e-6)
    assert got.item() == pytest.approx(2.5, abs=1e-5)
    # A larger margin activates sample 0 as well: (1 - 3 + 2.5) + (5 - 1 + 2.5), halved.
    got = triplet_hinge(t(anchor), t(positive), t(negative), margin=2.5, distance="sample")
    assert got.item() == pytest.approx((0.5 + 6.5) / 2, abs=1e-5)


def test_triplet_loss_directions_use_their_own_triplet():
    f_a = t([[0, 0, 0, 0], [1, 1, 1, 1]])
    f_ab = t([[0, 0, 0, 2], [1, 1, 1, 1]])
    f_b = t([[0, 0, 1, 0], [1, 2, 1, 1]])
    f_ba = t([[0, 0, 1, 0], [4, 1, 1, 1]])
    out = TripletDivsLoss()(ctx(f_a=f_a, f_ab=f_ab, f_b=f_b, f_ba=f_ba))
    fa, fab, fb, fba = ([v.flatten().tolist() for v in x] for x in (f_a, f_ab, f_b, f_ba))
    exp_a = sum(max(_dist(a, p) - _dist(a, n) + 1, 0) for a, p, n in zip(fa, fab, fb)) / 2
    exp_b = sum(max(_dist(a, p) - _dist(a, n) + 1, 0) for a, p, n in zip(fb, fba, fa)) / 2
    # A: sample 0 2 - 1 + 1 = 2, sample 1 0 - 1 + 1 = 0. B: sample 0 0 - 1 + 1 = 0, sample 1 sqrt(10) - 1 + 1.
    assert exp_a == pytest.approx(1.0, abs=1e-5)
    assert exp_b == pytest.approx(math.sqrt(10) / 2, abs=1e-5)
    assert out["A"].item() == pytest.approx(exp_a, abs=1e-6)
    assert out["B"].item() == pytest.approx(exp_b, abs=1e-6)


def test_triplet_last_axis_is_torch_triplet_margin_loss_and_differs_from_sample():
    g = torch.Generator().manual_seed(0)
    a, p, n = (torch.randn(3, 4, 5, 6, generator=g) for _ in range(3))
    ref = nn.TripletMarginLoss(margin=1.0, p=2)(a, p, n)
    got = triplet_hinge(a, p, n, margin=1.0, distance="last_axis")
    assert got.item() == pytest.approx(ref.item(), abs=1e-6)
    sample = triplet_hinge(a, p, n, margin=1.0, distance="sample")
    assert abs(sample.item() - got.item()) > 1e-2
    loss = TripletDivsLoss(TripletDivsLoss.Config(distance="last_axis"))
    out = loss(ctx(f_a=a, f_ab=p, f_b=n, f_ba=a * 0.5))
    assert out["A"].item() == pytest.approx(ref.item(), abs=1e-6)
    assert out["B"].item() == pytest.approx(nn.TripletMarginLoss(margin=1.0, p=2)(n, a * 0.5, a).item(), abs=1e-6)


# --------------------------------------------------------------------------------------------- adversarial


class AffineMeanD(nn.Module):
    """A fake discriminator: ``scale * mean over channels + shift``, a (N, 1, H, W) patch map."""

    def __init__(self, scale: float, shift: float):
        super().__init__()
        self.scale, self.shift = scale, shift
        self.calls = 0

    def forward(self, x):
        self.calls += 1
        return self.scale * x.mean(1, keepdim=True) + self.shift


def _adv_ctx():
    # Single-pixel, two-channel images so D's outputs are easy numbers: D(x) = scale * (c0 + c1) / 2 + shift.
    def img(*pairs):
        return torch.tensor(pairs, dtype=torch.float32).reshape(len(pairs), 2, 1, 1)

    return ctx(
        x_a=img((1, 1), (0, 2)), x_b=img((2, 2), (0, 0)),
        x_ab=img((0, 0), (2, 0)), x_ba=img((1, 3), (-1, 1)),
        x_aa=img((2, 0), (4, 4)), x_bb=img((0, 4), (1, 1)),
        discriminators={"A": AffineMeanD(1.0, 0.0), "B": AffineMeanD(2.0, 0.5)},
    )


def _mean(values):
    return sum(values) / len(values)


def test_adversarial_lsgan_generator_terms():
    c = _adv_ctx()
    out = AdversarialLoss(AdversarialLoss.Config(pool_size=0))(c)
    assert set(out) == {"A", "B"}
    # "A": D_B judges x_ab, D_B(x) = 2 * mean + 0.5: means 0 and 1 -> 0.5, 2.5.
    assert out["A"].item() == pytest.approx(_mean([(0.5 - 1) ** 2, (2.5 - 1) ** 2]))  # 1.25
    # "B": D_A judges x_ba, D_A(x) = mean: 2 and 0.
    assert out["B"].item() == pytest.approx(_mean([(2 - 1) ** 2, (0 - 1) ** 2]))  # 1.0


def test_adversarial_vanilla_generator_terms_are_bce_with_logits_against_ones():
    c = _adv_ctx()
    out = AdversarialLoss(AdversarialLoss.Config(mode="vanilla", pool_size=0))(c)

    def softplus_neg(z):  # BCE-with-logits against target 1: log(1 + exp(-z))
        return math.log1p(math.exp(-z))

    assert out["A"].item() == pytest.approx(_mean([softplus_neg(0.5), softplus_neg(2.5)]), rel=1e-6)
    assert out["B"].item() == pytest.approx(_mean([softplus_neg(2.0), softplus_neg(0.0)]), rel=1e-6)


def test_gan_loss_targets():
    pred = torch.tensor([[0.0, 2.0]])
    assert gan_loss(pred, True, "lsgan").item() == pytest.approx((1 + 1) / 2)
    assert gan_loss(pred, False, "lsgan").item() == pytest.approx((0 + 4) / 2)
    assert gan_loss(pred, False, "vanilla").item() == pytest.approx(
        _mean([math.log1p(math.exp(0.0)), math.log1p(math.exp(2.0))]), rel=1e-6)


def test_adversarial_discriminator_loss_without_pool():
    c = _adv_ctx()
    out = AdversarialLoss(AdversarialLoss.Config(pool_size=0)).discriminator_loss(c)
    assert set(out) == {"D_A", "D_B"}
    # D_A: real x_a -> means 1, 1; fake x_ba -> 2, 0.
    d_a = 0.5 * (_mean([(1 - 1) ** 2, (1 - 1) ** 2]) + _mean([2 ** 2, 0 ** 2]))
    # D_B: real x_b -> 2 * (2, 0) + 0.5 = 4.5, 0.5; fake x_ab -> 0.5, 2.5.
    d_b = 0.5 * (_mean([3.5 ** 2, 0.5 ** 2]) + _mean([0.5 ** 2, 2.5 ** 2]))
    assert out["D_A"].item() == pytest.approx(d_a)  # 1.0
    assert out["D_B"].item() == pytest.approx(d_b)  # 4.75


def test_adversarial_identity_fakes_add_the_identity_terms():
    c = _adv_ctx()
    loss = AdversarialLoss(AdversarialLoss.Config(pool_size=0, identity_fakes=0.5))
    out = loss(c)
    assert set(out) == {"A", "B", "idt_A", "idt_B"}
    assert out["A"].item() == pytest.approx(1.25)
    assert out["B"].item() == pytest.approx(1.0)
    # idt_A: D_A(x_aa) = 1, 4; idt_B: D_B(x_bb) = 2 * (2, 1) + 0.5 = 4.5, 2.5; both weighted 0.5.
    assert out["idt_A"].item() == pytest.approx(0.5 * _mean([0 ** 2, 3 ** 2]))
    assert out["idt_B"].item() == pytest.approx(0.5 * _mean([3.5 ** 2, 1.5 ** 2]))
    d = loss.discriminator_loss(c)
    # The identity outputs are extra fakes for the discriminator of their own domain.
    d_a = 0.5 * (0.0 + _mean([4.0, 0.0]) + _mean([1 ** 2, 4 ** 2]))
    d_b = 0.5 * (_mean([3.5 ** 2, 0.5 ** 2]) + _mean([0.5 ** 2, 2.5 ** 2]) + _mean([4.5 ** 2, 2.5 ** 2]))
    assert d["D_A"].item() == pytest.approx(d_a)
    assert d["D_B"].item() == pytest.approx(d_b)


def test_adversarial_with_real_conv_discriminator():
    conv_a = nn.Conv2d(1, 1, 1, bias=True)
    conv_b = nn.Conv2d(1, 1, 1, bias=True)
    with torch.no_grad():
        conv_a.weight.fill_(2.0), conv_a.bias.fill_(0.0)
        conv_b.weight.fill_(-1.0), conv_b.bias.fill_(1.0)
    x_ab = t([[0, 1, 0, 1]])
    x_ba = t([[1, 1, 1, 1]])
    c = ctx(x_a=x_ba, x_b=x_ab, x_ab=x_ab, x_ba=x_ba, discriminators={"A": conv_a, "B": conv_b})
    out = AdversarialLoss(AdversarialLoss.Config(pool_size=0))(c)
    # D_B(x_ab) = 1 - x_ab = (1, 0, 1, 0): (0 + 1 + 0 + 1) / 4; D_A(x_ba) = 2 everywhere: 1.
    assert out["A"].item() == pytest.approx(0.5)
    assert out["B"].item() == pytest.approx(1.0)


def test_adversarial_discriminator_loss_uses_the_pool_and_its_state_round_trips():
    loss = AdversarialLoss(AdversarialLoss.Config(pool_size=2))
    g = torch.Generator().manual_seed(1)
    c = _adv_ctx()
    for _ in range(3):
        c.x_ab, c.x_ba = torch.randn(2, 2, 1, 1, generator=g), torch.randn(2, 2, 1, 1, generator=g)
        loss.discriminator_loss(c)
    state = loss.extra_state_dict()
    clone = AdversarialLoss(AdversarialLoss.Config(pool_size=2))
    clone.load_extra_state_dict(state)
    for _ in range(4):
        c.x_ab, c.x_ba = torch.randn(2, 2, 1, 1, generator=g), torch.randn(2, 2, 1, 1, generator=g)
        a, b = loss.discriminator_loss(c), clone.discriminator_loss(c)
        assert a["D_A"].item() == b["D_A"].item() and a["D_B"].item() == b["D_B"].item()


# --------------------------------------------------------------------------------------------- image pool


def test_image_pool_of_size_zero_returns_its_input():
    pool = ImagePool(0)
    x = torch.randn(3, 1, 2, 2)
    assert pool.query(x) is x
    assert pool.images == []


def _images(n, seed):
    # Image i is filled with the value seed * 1000 + i, so every output can be traced back to its input.
    return [torch.full((1, 1, 2, 2), float(seed * 1000 + i)) for i in range(n)]


def _pool_values(pool):
    return sorted(float(v) for v in torch.cat(pool.images)[:, 0, 0, 0])


def test_image_pool_fills_then_returns_new_or_previously_seen_images():
    pool = ImagePool(3, seed=7)
    first = torch.cat(_images(3, 0))
    assert torch.equal(pool.query(first), first)  # filling: every image comes back as it is
    assert _pool_values(pool) == [0.0, 1.0, 2.0]
    seen = {0.0, 1.0, 2.0}
    returned_new = returned_old = 0
    for step in range(1, 41):
        expected_pool = _pool_values(pool)
        batch = torch.cat(_images(2, step))
        out = pool.query(batch)
        assert out.shape == batch.shape
        for new, got in zip(batch, out):
            value, new_value = float(got[0, 0, 0]), float(new[0, 0, 0])
            assert torch.equal(got, torch.full_like(got, value))
            if value == new_value:
                returned_new += 1
            else:
                assert value in seen  # a stored image seen before, never anything else
                returned_old += 1
                # The returned image leaves the pool and the new one takes its place.
                expected_pool.remove(value)
                expected_pool.append(new_value)
            seen.add(new_value)
        assert _pool_values(pool) == sorted(expected_pool)
    # Probability 1/2 each way: over 80 draws both branches happen about half the time.
    assert returned_new + returned_old == 80
    assert 20 <= returned_old <= 60


def test_image_pool_state_dict_round_trip_reproduces_future_outputs():
    pool = ImagePool(4, seed=3)
    for step in range(5):
        pool.query(torch.cat(_images(3, step)))
    state = pool.state_dict()
    assert state["size"] == 4 and state["images"].shape == (4, 1, 2, 2)
    clone = ImagePool(1, seed=999)
    clone.load_state_dict(state)
    assert clone.size == 4
    for step in range(5, 15):
        batch = torch.cat(_images(3, step))
        assert torch.equal(pool.query(batch), clone.query(batch))
    empty = ImagePool(2).state_dict()
    fresh = ImagePool(2, seed=5)
    fresh.load_state_dict(empty)
    assert fresh.images == []


# --------------------------------------------------------------------------------------------- needs


ALL_LOSSES = ["adversarial", "cycle", "identity", "domain", "ssim_disc", "triplet_divs"]


@pytest.fixture()
def real_registry():
    registry.refresh()
    yield
    registry.refresh()


@pytest.mark.parametrize("name", ALL_LOSSES)
def test_mdi_produces_every_loss_need(real_registry, name):
    loss_cls = registry.load("losses", name)
    assert loss_cls.needs
    assert set(loss_cls.needs) <= set(MDIMethod.produces())


def test_cyclegan_produces_only_the_image_level_needs(real_registry):
    produces = set(CycleGANMethod.produces())
    for name in ("cycle", "identity", "adversarial"):
        assert set(registry.load("losses", name).needs) <= produces
    for name in ("domain", "ssim_disc", "triplet_divs"):
        assert not set(registry.load("losses", name).needs) <= produces


def test_mdi_produces_names():
    names = set(MDIMethod.produces())
    assert names == {"x_a", "x_b", "y_a", "y_b", "f_a", "f_b", "x_ab", "x_ba", "y_ab", "y_ba", "f_ab", "f_ba",
                     "x_aba", "x_bab", "x_aa", "x_bb"}
    assert not any(n.startswith("_") for n in names)


# --------------------------------------------------------------------------------------------- real MDI forward


def _tiny_mdi():
    torch.manual_seed(0)
    cfg = MDIMethod.Config(ngf=4, nef=4, ndf=4, n_blocks=1, invariant_blocks=2, n_layers_d=2)
    return MDIMethod(cfg, channels=1).eval()


def _count_calls(module):
    calls = []
    module.register_forward_hook(lambda m, args, out: calls.append(1))
    return calls


def test_mdi_context_shapes_and_batched_invariant_model():
    method = _tiny_mdi()
    g = torch.Generator().manual_seed(1)
    x_a = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    x_b = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    with torch.no_grad():
        c = method.context(x_a, x_b)
        assert c.y_a.shape == (2, 1, 16, 16) and c.y_b.shape == (2, 1, 16, 16)
        assert c.f_a.shape == (2, 4, 16, 16)
        assert c.x_ab.shape == (2, 1, 16, 16) and c.x_ba.shape == (2, 1, 16, 16)
        assert c.x_aba.shape == (2, 1, 16, 16) and c.x_aa.shape == (2, 1, 16, 16)
        assert (c.y_a >= 0).all()  # self-abstraction rectifies
        # One batched call of M over both domains equals separate calls.
        y_a, f_a = method.M(x_a)
        y_b, f_b = method.M(x_b)
        assert torch.allclose(c.y_a, y_a, atol=1e-5) and torch.allclose(c.f_a, f_a, atol=1e-5)
        assert torch.allclose(c.y_b, y_b, atol=1e-5) and torch.allclose(c.f_b, f_b, atol=1e-5)
        y_ab, f_ab = method.M(c.x_ab)
        y_ba, f_ba = method.M(c.x_ba)
        assert torch.allclose(c.y_ab, y_ab, atol=1e-5) and torch.allclose(c.f_ab, f_ab, atol=1e-5)
        assert torch.allclose(c.y_ba, y_ba, atol=1e-5) and torch.allclose(c.f_ba, f_ba, atol=1e-5)
        # The paper's notation: x_ab = G_IB(y_a), x_aba = G_IA(y_ab), x_aa = G_IA(y_a).
        assert torch.allclose(c.x_ab, method.G_IB(y_a), atol=1e-5)
        assert torch.allclose(c.x_ba, method.G_IA(y_b), atol=1e-5)
        assert torch.allclose(c.x_aba, method.G_IA(c.y_ab), atol=1e-5)
        assert torch.allclose(c.x_aa, method.G_IA(c.y_a), atol=1e-5)
        assert c.discriminators["A"] is method.D_A and c.discriminators["B"] is method.D_B


def test_mdi_context_is_lazy_and_cached():
    method = _tiny_mdi()
    m_calls, ga_calls, gb_calls = (_count_calls(n) for n in (method.M, method.G_IA, method.G_IB))
    x_a, x_b = torch.rand(2, 1, 16, 16) * 2 - 1, torch.rand(2, 1, 16, 16) * 2 - 1
    with torch.no_grad():
        c = method.context(x_a, x_b)
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (0, 0, 0)
        y_a = c.y_a
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (1, 0, 0)
        assert c.y_a is y_a
        _ = c.y_b, c.f_a, c.f_b  # same batched call
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (1, 0, 0)
        x_ab = c.x_ab
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (1, 0, 1)
        assert c.x_ab is x_ab
        _ = c.y_ab  # needs x_ba too (one batched M call over both translations)
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (2, 1, 1)
        _ = c.y_ba, c.f_ab, c.f_ba
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (2, 1, 1)
        _ = c.x_aba, c.x_aba
        assert (len(m_calls), len(ga_calls), len(gb_calls)) == (2, 2, 1)


def test_losses_run_on_a_real_mdi_context():
    method = _tiny_mdi()
    x_a, x_b = torch.rand(2, 1, 16, 16) * 2 - 1, torch.rand(2, 1, 16, 16) * 2 - 1
    with torch.no_grad():
        c = method.context(x_a, x_b)
        for loss in (CycleLoss(), IdentityLoss(), DomainLoss(), SSIMDiscLoss(), TripletDivsLoss(),
                     AdversarialLoss(AdversarialLoss.Config(pool_size=0))):
            out = loss(c)
            for v in out.values():
                assert v.dim() == 0 and torch.isfinite(v) and v.item() >= 0
        ssim_out = SSIMDiscLoss()(c)
        assert ssim_out["A"].item() == pytest.approx(
            (1 - _skimage_ssim(c.y_a[0, 0].double().numpy(), c.y_ab[0, 0].double().numpy())
             + 1 - _skimage_ssim(c.y_a[1, 0].double().numpy(), c.y_ab[1, 0].double().numpy())) / 4, abs=1e-5)
        domain = DomainLoss()(c)
        assert domain["A"].item() == pytest.approx(F.l1_loss(c.y_ab, c.y_a).item())
