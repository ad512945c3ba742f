"""FDN's losses (Tang et al.; reference code dawnos/fdn-pr): reconstruction and the two adversarial terms on codes.

* ``reconstruction``: each image of the pair against its decoding from its own two codes; pixel L2 (the conference
  version; the reference code's ``recon_loss_type: L2``, ``nn.MSELoss``), or L1.
* ``appearance_compat``: the appearance-compatibility discriminator ``D_app`` sees each place code with its own
  appearance code (real) and with the appearance code of the image at the same position of the other domain's batch
  (fake: the appearance codes swapped across the pair's two domains).
* ``place_domain``: ``D_place`` sees two place codes of one domain (real) and two of different domains (fake). Each
  batch is split in halves: real pairs are (A first half, A second half) and (B first half, B second half); fake
  pairs (A first half, B second half) and (B first half, A second half), so each code appears once in each role.
  ``fakes: released`` takes the released code's fakes instead, (A first half, B first half) and (B first half,
  A second half), in which B's first half appears twice and B's second half never.

Adversarial terms are LSGAN by default (``mode: lsgan``; ``vanilla``: the non-saturating cross-entropy). The
discriminators minimise ``(L(real, 1) + L(fake, 0)) / 2`` on detached codes; the autoencoder minimises the same with
the targets flipped, ``(L(fake, 1) + L(real, 0)) / 2``, as the reference code does.

The reference code's two Wasserstein criteria are the other modes (``gan_type: wgan-gp`` / ``wgan-div`` there): the
critic minimises ``mean(D(fake)) - mean(D(real)) + penalty_weight * penalty`` and the autoencoder
``mean(D(real)) - mean(D(fake))``, with no halving. The penalty is taken on the discriminator's input, the two codes
stacked on channels (``D.stack``): ``wgan_gp`` (Gulrajani et al. 2017) at a random point between each real and fake
input, ``mean((|grad| - 1)^2)``; ``wgan_div`` at the real and at the fake inputs, the mean of ``mean(|grad|^2)`` over
the two, as the reference code computes it (power 2; the WGAN-div paper, Wu et al. 2018, recommends power 6). The
gradient's norm is over each sample's whole input (``penalty_norm: sample``, Gulrajani et al.) or, as the
reference code takes it (``torch.norm(gradients, dim=1)``), over channels at each grid position
(``penalty_norm: position``). The reference's weights ``weight_gp`` and ``weight_div`` are both 10. Each loss returns one term for
the pair (``all``), so the recipe's weights are the reference code's (reconstruction 1, appearance 0.003, place
0.01): its reconstruction term is the mean of the two images' errors, as here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from ..config import bounded
from ..errors import deprecated
from .adversarial import gan_loss
from .base import ConstraintLoss

__all__ = ["ReconstructionLoss", "AppearanceCompatLoss", "PlaceDomainLoss"]


class ReconstructionLoss(ConstraintLoss):
    """``(d(x_a, rec_a) + d(x_b, rec_b)) / 2`` with ``d`` the mean squared (``l2``) or absolute (``l1``) error."""

    needs = ("x_a", "x_b", "rec_a", "rec_b")

    @dataclass
    class Config:
        kind: Literal["l2", "l1"] = "l2"

    def forward(self, ctx):
        d = F.mse_loss if self.config.kind == "l2" else F.l1_loss
        value = 0.5 * (d(ctx.rec_a.float(), ctx.x_a.float()) + d(ctx.rec_b.float(), ctx.x_b.float()))
        return {"all": value}


WASSERSTEIN = ("wgan_gp", "wgan_div")


@dataclass
class CriticOptions:
    """The GAN criterion of a code adversary (the options both FDN adversarial losses share).

    Attributes:
        mode: the GAN criterion: ``lsgan`` (the reference configs'), ``vanilla``, or the reference code's
            Wasserstein critics ``wgan_gp`` and ``wgan_div``.
        penalty_weight: weight of the critic's gradient penalty in the ``wgan_*`` modes (the reference's
            ``weight_gp`` / ``weight_div``, both 10); unused by the others.
        penalty_norm: the gradient's norm in the penalty: over each sample's input (``sample``) or over channels
            at each position (``position``, the reference code's).
    """

    mode: Literal["lsgan", "vanilla", "wgan_gp", "wgan_div"] = "lsgan"
    penalty_weight: float = bounded(10.0, min=0.0)
    penalty_norm: Literal["sample", "position"] = "sample"


def _two_sided(real: torch.Tensor, fake: torch.Tensor, mode: str, flipped: bool) -> torch.Tensor:
    if mode in WASSERSTEIN:
        gap = real.float().mean() - fake.float().mean()
        return gap if flipped else -gap
    if flipped:
        return 0.5 * (gan_loss(fake, True, mode) + gan_loss(real, False, mode))
    return 0.5 * (gan_loss(real, True, mode) + gan_loss(fake, False, mode))


def _judge(net, first: list[torch.Tensor], second: list[torch.Tensor]
           ) -> tuple[tuple[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """``net`` on the real pairs and on the fake pairs in one call (its layer norm is per sample): the (real, fake)
    logits and the (real, fake) stacked inputs."""
    stacked = net.stack(torch.cat(first), torch.cat(second))
    pred = net.predict(stacked)
    half = pred.shape[0] // 2
    return pred.split(half), stacked.split(half)


def gradient_penalty(net, real: torch.Tensor, fake: torch.Tensor, mode: str, norm: str = "sample") -> torch.Tensor:
    """The critic's gradient penalty on stacked inputs (``net.predict``'s argument): ``wgan_gp``, the mean of
    ``(|grad| - 1)^2`` at a random point between each real and fake input (one uniform draw per sample, from
    torch's generator); ``wgan_div``, the mean of ``|grad|^2`` at the real and at the fake inputs, averaged. ``norm``:
    over each sample's whole input (``sample``) or over channels at each position (``position``)."""
    real, fake = real.detach(), fake.detach()
    if mode == "wgan_gp":
        alpha = torch.rand((real.shape[0],) + (1,) * (real.ndim - 1), device=real.device, dtype=real.dtype)
        points, target = [alpha * real + (1 - alpha) * fake], 1.0
    elif mode == "wgan_div":
        points, target = [real, fake], 0.0
    else:
        raise ValueError(f"no gradient penalty for mode {mode!r}")
    terms = []
    for x in points:
        x = x.requires_grad_(True)
        (grad,) = torch.autograd.grad(net.predict(x).float().sum(), x, create_graph=True)
        grad = grad.float()
        slopes = grad.flatten(1).norm(dim=1) if norm == "sample" else grad.norm(dim=1)
        terms.append(((slopes - target) ** 2).mean())
    return sum(terms) / len(terms)


class _CodeAdversarialLoss(ConstraintLoss):
    """An adversarial term on codes: ``_preds(ctx, detach)`` gives the discriminator's (real, fake) predictions and
    its (real, fake) stacked inputs; the autoencoder's term has the targets flipped, the discriminator's (with the
    gradient penalty of the ``wgan_*`` modes) is logged as ``d_term``."""

    uses_discriminators = True
    d_term = ""

    def _preds(self, ctx, detach: bool) -> tuple[torch.Tensor, torch.Tensor]:  # pragma: no cover - interface
        raise NotImplementedError

    def forward(self, ctx):
        (real, fake), _ = self._preds(ctx, detach=False)
        return {"all": _two_sided(real, fake, self.config.mode, flipped=True)}

    def discriminator_loss(self, ctx):
        (real, fake), inputs = self._preds(ctx, detach=True)
        c = self.config
        loss = _two_sided(real, fake, c.mode, flipped=False)
        if c.mode in WASSERSTEIN and c.penalty_weight > 0:
            net = getattr(ctx.method, self.d_term)
            loss = loss + c.penalty_weight * gradient_penalty(net, *inputs, c.mode, c.penalty_norm)
        return {self.d_term: loss}


class AppearanceCompatLoss(_CodeAdversarialLoss):
    """Place codes with their own appearance codes (real) or with the other domain's (fake), judged by ``D_app``."""

    needs = ("p_a", "p_b", "a_a", "a_b")
    d_term = "D_app"

    @dataclass
    class Config(CriticOptions):
        """Options of ``appearance_compat``."""

    def _preds(self, ctx, detach: bool):
        p_a, p_b, a_a, a_b = ctx.p_a, ctx.p_b, ctx.a_a, ctx.a_b
        if detach:
            p_a, p_b, a_a, a_b = p_a.detach(), p_b.detach(), a_a.detach(), a_b.detach()
        place = torch.cat([p_a, p_b])
        return _judge(ctx.method.D_app, [place, place], [torch.cat([a_a, a_b]), torch.cat([a_b, a_a])])


class PlaceDomainLoss(_CodeAdversarialLoss):
    """Two place codes of one domain (real) or of two domains (fake), judged by ``D_place``; the batch size must be
    even (each batch is split in halves)."""

    needs = ("p_a", "p_b")
    d_term = "D_place"

    @dataclass
    class Config(CriticOptions):
        """Options of ``place_domain``.

        Attributes:
            fakes: the fake pairs: ``paper`` (each code once in each role) or ``released`` (the released code's
                pairs); ``reference`` is the deprecated name of ``released``.
        """

        fakes: Literal["paper", "released", "reference"] = "paper"

        def check(self) -> None:
            if self.fakes == "reference":
                deprecated("place_domain: fakes 'reference' is now called 'released'")
                self.fakes = "released"

    @staticmethod
    def check_train(train) -> None:
        """Called when the recipe is loaded: the halves need an even batch of at least 2."""
        if train.batch_size < 2 or train.batch_size % 2:
            raise ValueError(f"place_domain splits each batch in halves, so train.batch_size must be even and at "
                             f"least 2; got {train.batch_size}")

    def _preds(self, ctx, detach: bool):
        p_a, p_b = (ctx.p_a.detach(), ctx.p_b.detach()) if detach else (ctx.p_a, ctx.p_b)
        n = p_a.shape[0] // 2
        a1, a2, b1, b2 = p_a[:n], p_a[n:2 * n], p_b[:n], p_b[n:2 * n]
        fake_second = [b2, a2] if self.config.fakes == "paper" else [b1, a2]
        return _judge(ctx.method.D_place, [a1, b1, a1, b1], [a2, b2, *fake_second])
