"""The head adaptation contract (domadapt.adaptation): per-group updates, the gradient reversal layer, resolving
recipe entries and DANN's terms (every registered method goes through the conformance kit's check_adaptation in
tests/test_conformance.py)."""

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from domadapt.adaptation import (HeadBatch, HeadSpec, grad_reverse, resolve_adaptations,
                                 train_adapted_head)
from domadapt.adaptations.dann import DANN, domain_classifier
from domadapt.errors import RecipeError, TrainingError
from domadapt.head_training import HeadTraining


class TinyHead(nn.Module):
    """A split head without dropout or batch norm: features (conv, ReLU, pool) then a linear classifier."""

    def __init__(self, classes=3):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.ReLU(), nn.AdaptiveAvgPool2d(2))
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(16, classes))

    def forward(self, x):
        return self.classifier(self.features(x))


def spec(classes=3, lr=1e-2):
    return HeadSpec.cross_entropy(classes, task="test", lr=lr)


def batches(steps, seed=0, n=8, offset=1.0, epochs=1):
    """Class k: a bright quadrant k of a 8 x 8 image; the target domain adds ``offset``."""
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        y = torch.randint(0, 3, (n,), generator=g)
        x = -torch.ones(n, 1, 8, 8)
        for i, k in enumerate(y.tolist()):
            x[i, 0, (k // 2) * 4:(k // 2) * 4 + 4, (k % 2) * 4:(k % 2) * 4 + 4] = 1.0
        x = x + 0.1 * torch.randn(x.shape, generator=g)
        t = x.flip(0) + offset
        yield HeadBatch(x, y, t, step, steps, 1 + step * epochs // steps, g)


def test_step_groups_updates_each_group_from_its_own_loss_only():
    a, b = nn.Linear(2, 1), nn.Linear(1, 1)
    x = torch.randn(4, 2)
    with HeadTraining("test head", 1, "cpu") as run:
        run.optimizer(a.parameters(), "sgd", 0.1, group="head")
        run.optimizer(b.parameters(), "sgd", 0.1, group="critic")
        before_a, before_b = copy.deepcopy(a.state_dict()), copy.deepcopy(b.state_dict())
        out = b(a(x))
        # The head's loss reaches b's parameters too, but only the critic's loss may update them (and the
        # critic's loss, computed on a detached input, never reaches a).
        run.step_groups({"head": out.pow(2).mean(), "critic": b(a(x).detach()).mean()}, epoch=1)
    assert not torch.equal(before_a["weight"], a.weight) and not torch.equal(before_b["weight"], b.weight)
    # b moved by the critic's gradient alone: d mean(b(h)) / d w = mean(h)
    h = nn.functional.linear(x, before_a["weight"], before_a["bias"])
    assert torch.allclose(b.weight, before_b["weight"] - 0.1 * h.mean(0, keepdim=True), atol=1e-6)


def test_step_groups_one_loss_for_two_groups_is_one_backward_into_both():
    a, b = nn.Linear(2, 1), nn.Linear(1, 1)
    x = torch.randn(4, 2)
    with HeadTraining("test head", 1, "cpu") as run:
        run.optimizer(a.parameters(), "sgd", 0.1, group="head")
        run.optimizer(b.parameters(), "sgd", 0.1, group="critic")
        loss = b(a(x)).pow(2).mean()
        ga, gb = torch.autograd.grad(loss, [a.weight, b.weight], retain_graph=True)
        wa, wb = a.weight.detach().clone(), b.weight.detach().clone()
        run.step_groups({"head": loss, "critic": loss}, epoch=1)
    assert torch.allclose(a.weight, wa - 0.1 * ga) and torch.allclose(b.weight, wb - 0.1 * gb)


def test_step_groups_refuses_non_finite_losses_and_unknown_groups():
    a = nn.Linear(2, 1)
    with HeadTraining("test head", 1, "cpu", lr_key="task.lr") as run:
        run.optimizer(a.parameters(), "adam", 1e-3)
        with pytest.raises(TrainingError, match=r"test head: the 'head' loss became nan in epoch 3.*task\.lr"):
            run.step_groups({"head": a(torch.full((1, 2), float("nan"))).sum()}, epoch=3)
        with pytest.raises(KeyError, match="no optimiser group 'critic'; made: head"):
            run.step_groups({"critic": a(torch.ones(1, 2)).sum()}, epoch=1)


def test_gradient_reversal_is_identity_forward_and_negated_backward():
    x = torch.randn(5, requires_grad=True)
    y = grad_reverse(x, 0.25)
    assert torch.equal(y, x)
    (y * torch.arange(5.0)).sum().backward()
    assert torch.allclose(x.grad, -0.25 * torch.arange(5.0))


def test_resolve_adaptations_builds_each_entry_and_names_bad_ones():
    assert resolve_adaptations(None) == []
    [(name, method)] = resolve_adaptations({"name": "dann", "hidden": [32]})
    assert name == "dann" and isinstance(method, DANN) and method.config.hidden == [32]
    assert [n for n, _ in resolve_adaptations([{"name": "dann"}, {"name": "se"}])] == ["dann", "se"]
    with pytest.raises(RecipeError, match=r"task\.adaptation\.name: .*nope"):
        resolve_adaptations({"name": "nope"})
    with pytest.raises(RecipeError, match=r"task\.adaptation\[1\].*hiden"):
        resolve_adaptations([{"name": "se"}, {"name": "dann", "hiden": [3]}])
    with pytest.raises(RecipeError, match=r"task\.adaptation.*hidden"):
        resolve_adaptations({"name": "dann", "hidden": [0]})
    with pytest.raises(RecipeError, match="named twice"):
        resolve_adaptations([{"name": "dann"}, {"name": "dann"}])
    with pytest.raises(RecipeError, match="expected a mapping with a head adaptation 'name'"):
        resolve_adaptations(["dann"])


def test_dann_domain_classifier_is_the_papers_mnist_one():
    # Ganin et al.'s MNIST architecture: the domain classifier fc 100 - ReLU - fc 1 on the feature extractor's 768
    # outputs (48 maps of 4 x 4).
    net = domain_classifier(768, [100])
    assert [(m.in_features, m.out_features) for m in net if isinstance(m, nn.Linear)] == [(768, 100), (100, 1)]
    assert sum(p.numel() for p in net.parameters()) == (768 * 100 + 100) + (100 + 1) == 77_001


def test_dann_schedule_follows_the_paper():
    m = DANN()
    assert m.lam(0.0) == 0.0 and abs(m.lam(1.0) - (2 / (1 + torch.exp(torch.tensor(-10.0)).item()) - 1)) < 1e-9
    assert 0.98 < m.lam(0.5) < 1.0  # 2 / (1 + e^-5) - 1 = 0.987
    assert m.lr_factor(0.0) == 1.0 and abs(m.lr_factor(1.0) - 11 ** -0.75) < 1e-12
    assert DANN(DANN.Config(anneal_lr=False)).lr_factor(0.7) == 1.0
    assert DANN(DANN.Config(gamma=0.0, weight=0.3)).lam(0.0) == 0.3


def test_dann_features_get_the_reversed_domain_gradient():
    torch.manual_seed(0)
    head, method = TinyHead(), DANN(DANN.Config(gamma=0.0, weight=0.5))
    batch = next(batches(1))
    method.spec = spec()
    method.setup(head, spec(), batch)
    losses, logs = method.losses(head, batch)
    assert losses["head"] is losses["discriminator"] and set(logs) >= {"supervised", "domain", "lambda"}
    params = list(head.features.parameters())
    g_total = torch.autograd.grad(losses["head"], params)
    f = head.features(torch.cat((batch.source, batch.target)))
    g_sup = torch.autograd.grad(F.cross_entropy(head.classifier(f[:8]), batch.labels), params, retain_graph=True)
    d = torch.cat((torch.zeros(8), torch.ones(8)))
    g_dom = torch.autograd.grad(F.binary_cross_entropy_with_logits(method.discriminator(f.flatten(1)).squeeze(1), d),
                                params)
    for t, s, dm in zip(g_total, g_sup, g_dom):
        assert torch.allclose(t, s - 0.5 * dm, atol=1e-6)


def test_a_method_without_features_needs_none():
    class Head(nn.Module):  # no features / classifier split
        def __init__(self):
            super().__init__()
            self.net = nn.Sequential(nn.Flatten(), nn.Linear(64, 3))

        def forward(self, x):
            return self.net(x)

    with HeadTraining("dann head", 2, "cpu") as run:
        with pytest.raises(RecipeError, match="'dann' reads the head's features, but the head Head has no"):
            train_adapted_head(run, DANN(), Head(), spec(), batches(2))


def test_dann_can_run_under_the_papers_sgd():
    head, method = TinyHead(), DANN(DANN.Config(optimizer="paper"))
    batch = next(batches(1))
    method.spec = spec()
    method.setup(head, spec(), batch)
    groups = method.groups(head)
    assert {g.kind for g in groups.values()} == {"sgd"} and {g.lr for g in groups.values()} == {0.01}
    assert {g.momentum for g in groups.values()} == {0.9}
    default = DANN()
    default.spec = spec()
    default.setup(head, spec(), batch)
    assert {g.kind for g in default.groups(head).values()} == {"adam"}
