"""One training step's forward passes: the recipe's method and losses built and wired into the generator update
(every loss term and their weighted sum) and the discriminator update (the adversarial losses' discriminator
terms). On the run's first step each loss sees a context that lets it read only the tensors it declares, and each
term must be a scalar tensor: a loss breaking either contract is named in a one-line error.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ..data.transforms import size_hw
from ..errors import TrainingError
from ..nets.winograd import set_convolution
from ..recipe import Recipe

__all__ = ["build_method", "build_losses", "trainable_loss_parameters", "place_method", "GeneratorStep",
           "DiscriminatorStep", "set_requires_grad"]


def build_method(recipe: Recipe) -> nn.Module:
    """The recipe's method with freshly initialised nets (seeded by the recipe's seed), told the recipe's domain
    names, its 3 x 3 convolutions computing by ``train.convolution``."""
    torch.manual_seed(recipe.seed)
    extra = {}
    if recipe.method.cls.takes_image_size:
        extra["image_size"] = size_hw(recipe.data.image_size)  # nets whose shapes depend on it (FDN's linear toy)
    method = recipe.method.build(channels=recipe.data.channels, **extra)
    method.set_domains(recipe.domain_names)
    if recipe.train.convolution != "direct":
        set_convolution(method, recipe.train.convolution)
    return method


def build_losses(recipe: Recipe, device: torch.device | str) -> list[tuple[str, float, nn.Module]]:
    """``(name, weight, loss)`` for every loss of the recipe, on ``device`` (a loss may hold buffers or a frozen
    network: a perceptual loss's backbone)."""
    return [(spec.name, spec.weight, spec.build().to(device)) for spec in recipe.losses]


def trainable_loss_parameters(loss: nn.Module) -> dict[str, nn.Parameter]:
    """A loss's parameters that are trained (with the generator side); frozen nets are not."""
    return {n: p for n, p in loss.named_parameters() if p.requires_grad}


def place_method(method: nn.Module, recipe: Recipe, device: torch.device | str,
                 channels_last: bool | None = None) -> nn.Module:
    """``method`` on ``device``, in the memory format it trains in: ``channels_last`` when given (the layout a run
    chose or kept in its checkpoint), else the recipe's ``train.channels_last`` (``auto`` unresolved: contiguous)."""
    method = method.to(device)
    if channels_last is None:
        channels_last = recipe.train.channels_last is True
    if channels_last:
        method = method.to(memory_format=torch.channels_last)
    return method


def _check_term(value: Any, loss: str, term: str) -> None:
    """A loss term is a scalar tensor (what the objective sums and the log records); anything else is the loss's
    error, said as such rather than failing later in the sum or the log."""
    if not isinstance(value, torch.Tensor) or value.dim() != 0:
        what = f"a tensor of shape {tuple(value.shape)}" if isinstance(value, torch.Tensor) else type(value).__name__
        raise TrainingError(f"loss {loss!r} gave term {term!r} as {what}, not a scalar tensor; reduce it (for "
                            f"example .mean() over the batch) in the loss")


class _DeclaredReads:
    """A step's context as one loss sees it on the run's first step: reading a tensor that the loss does not
    declare (``needs_for``) is its error, said at once (a lazy context would otherwise compute it silently)."""

    _ALWAYS = frozenset({"method", "domains", "discriminators"})

    def __init__(self, ctx: Any, loss: str, needs: tuple[str, ...]):
        self._ctx, self._loss, self._allowed = ctx, loss, set(needs) | self._ALWAYS

    def __getattr__(self, item: str) -> Any:
        if item.startswith("__") or item in self._allowed:
            return getattr(self._ctx, item)
        declared = ", ".join(sorted(self._allowed - self._ALWAYS)) or "nothing"
        raise TrainingError(f"loss {self._loss!r} read context tensor {item!r}, which it does not declare (its "
                            f"needs: {declared}); add it to the loss's needs (or needs_for)")


def _view(ctx: Any, name: str, loss: Any, check: bool) -> Any:
    return _DeclaredReads(ctx, name, tuple(loss.needs_for(loss.config))) if check else ctx


class GeneratorStep(nn.Module):
    """Forward of the generator update: the context, every loss term, their weighted sum.

    Holds the method's generator nets as its submodules (so DDP reduces exactly their gradients); the
    discriminators are reached through the context and are frozen during this step.
    """

    def __init__(self, method: nn.Module, losses: list[tuple[str, float, nn.Module]]):
        super().__init__()
        self.nets = nn.ModuleDict(method.generator_nets())
        # Losses with trainable parameters are submodules too, so DDP reduces their gradients.
        self.loss_nets = nn.ModuleDict({n: l for n, _, l in losses if trainable_loss_parameters(l)})
        self._method = [method]  # a list, so the method is not registered as a submodule
        self.losses = losses
        self.check_reads = True  # the first step checks that each loss reads only what it declares

    def forward(self, x_a: torch.Tensor, x_b: torch.Tensor, domains: tuple[str, str] = ("A", "B")):
        ctx = self._method[0].context(x_a, x_b, domains)
        total = x_a.new_zeros((), dtype=torch.float32)
        terms: dict[str, torch.Tensor] = {}
        for name, weight, loss in self.losses:
            for direction, value in loss(_view(ctx, name, loss, self.check_reads)).items():
                _check_term(value, name, direction)
                terms[f"{name}_{direction}"] = value.detach()
                if weight:
                    total = total + weight * value.float()
        self.check_reads = False
        return total, terms, ctx


class DiscriminatorStep(nn.Module):
    """Forward of the discriminator update: the adversarial losses' discriminator terms."""

    def __init__(self, method: nn.Module, losses: list[tuple[str, float, nn.Module]]):
        super().__init__()
        self.nets = nn.ModuleDict(method.discriminator_nets())
        self.losses = [(n, w, l) for n, w, l in losses if l.uses_discriminators]
        self.check_reads = True

    def forward(self, ctx):
        total = ctx.x_a.new_zeros((), dtype=torch.float32)
        terms: dict[str, torch.Tensor] = {}
        for name, weight, loss in self.losses:
            for key, value in loss.discriminator_loss(_view(ctx, name, loss, self.check_reads)).items():
                _check_term(value, name, key)
                terms[key] = value.detach()
                total = total + value.float()
        self.check_reads = False
        return total, terms


def set_requires_grad(nets: nn.Module, flag: bool) -> None:
    """Freeze (``False``) or unfreeze every parameter of ``nets``."""
    for p in nets.parameters():
        p.requires_grad_(flag)
