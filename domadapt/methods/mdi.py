"""MDI: the multispectral domain invariant model of Han, Hwang, Kim and Choi (ICRA 2020), on CycleGAN.

One invariant model ``M`` (shared by both domains) maps an image to a 1-channel invariant image ``Y = M(X)``; the
generator of each domain maps an invariant image back to an image of that domain: ``G_IA`` maps the invariant
image I to domain A and ``G_IB`` to B (the paper's ``G_A`` and ``G_B``; named as CycleGAN's ``G_AB`` maps A to
B). The translation of ``X_A`` into B is ``X_AB = G_IB(M(X_A))``, and ``Y_AB = M(X_AB)``. The full objective, Eq. (6), is
``L_adv + L_cycle + lambda_0 L_domain + lambda_1 L_disc + lambda_2 L_divs`` (lambdas 1, 0.1, 0.1), each term for
both directions; which terms are used, and their weights, is the recipe's ``losses``.

Both domains go through ``M`` in one batch (``M`` is shared and instance norm is per sample, so the result is the
same as two calls; with ``norm: batch`` they go separately); each tensor is computed only when a loss in the
recipe reads it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import torch

from ..config import bounded
from ..nets import (CheckpointLevel, InvariantModel, NLayerDiscriminator, ResnetGenerator, init_weights,
                    keep_grad_channels_last, set_checkpointing)
from .base import (MODEL_RANGE, NONNEGATIVE, Method, TranslationContext, VisualRow, check_gan_image_size,
                   input_labels, item_of, net_output)


@dataclass(eq=False)
class MDIContext(TranslationContext):
    """Tensors of one MDI step, in the paper's notation (lower case): ``y_a = M(x_a)`` with halfway feature
    ``f_a``; ``x_ab = G_IB(y_a)``; ``y_ab, f_ab = M(x_ab)``; ``x_aba = G_IA(y_ab)``; identity ``x_aa = G_IA(y_a)``."""

    def _invariant_pair(self, first: torch.Tensor, second: torch.Tensor) -> tuple[torch.Tensor, ...]:
        M = self.method.M
        if self.method.config.norm == "batch":
            # Batch statistics would mix the domains: keep them apart as the released code does.
            (y1, f1), (y2, f2) = M(first), M(second)
            return y1, y2, f1, f2
        y, f = M(torch.cat([first, second]))
        keep_grad_channels_last(f)  # the slices below would send its gradient back channels-first
        n = first.shape[0]
        return y[:n], y[n:], f[:n], f[n:]

    @functools.cached_property
    def _real(self) -> tuple[torch.Tensor, ...]:
        return self._invariant_pair(self.x_a, self.x_b)

    @functools.cached_property
    def _fake(self) -> tuple[torch.Tensor, ...]:
        return self._invariant_pair(self.x_ab, self.x_ba)

    y_a = item_of("_real", 0, "``M(x_a)``: the invariant image of the first batch (``invariant_channels`` "
                              "non-negative maps, full size).")

    y_b = item_of("_real", 1, "``M(x_b)``: the invariant image of the second batch.")

    f_a = item_of("_real", 2, "The halfway feature of ``x_a`` (the output of ``M_L``), which the diversity triplet "
                              "compares (Eq. 5).")

    f_b = item_of("_real", 3, "The halfway feature of ``x_b`` (the output of ``M_L``).")

    x_ab = net_output("G_IB", "y_a", "``G_IB(y_a)``: the first batch translated into domain B.")

    x_ba = net_output("G_IA", "y_b", "``G_IA(y_b)``: the second batch translated into domain A.")

    y_ab = item_of("_fake", 0, "``M(x_ab)``: the invariant image of the first batch's translation into B.")

    y_ba = item_of("_fake", 1, "``M(x_ba)``: the invariant image of the second batch's translation into A.")

    f_ab = item_of("_fake", 2, "The halfway feature of ``x_ab``.")
    f_ba = item_of("_fake", 3, "The halfway feature of ``x_ba``.")
    x_aba = net_output("G_IA", "y_ab", "``G_IA(y_ab)``: the first batch translated into B and back into A (the cycle, "
                                      "Eq. 2).")

    x_bab = net_output("G_IB", "y_ba", "``G_IB(y_ba)``: the second batch translated into A and back into B (the cycle, "
                                      "Eq. 2).")

    x_aa = net_output("G_IA", "y_a", "``G_IA(y_a)``: the first batch regenerated in its own domain from its invariant "
                                    "image (identity mapping).")

    x_bb = net_output("G_IB", "y_b", "``G_IB(y_b)``: the second batch regenerated in its own domain from its invariant "
                                    "image.")


class MDIMethod(Method):
    """CycleGAN generators and discriminators around one shared invariant model ``M``.

    Config:
        ngf, n_blocks: width and residual blocks of the generators (CycleGAN ``resnet_9blocks``: 64, 9).
        nef, invariant_blocks: width and residual blocks of ``M`` (released MDII code: 64, 9).
        ndf, n_layers_d: the 70x70 PatchGAN discriminators (64, 3).
        invariant_channels: channels of the invariant image (1 in the paper).
        invariant_dropout: ``Dropout(0.5)`` inside each residual block of ``M``, as in the released code (whose
            ``--no_dropout`` reaches only the generators; ``M`` keeps its dropout unless ``--no_dropoutE`` is
            given, and no released command gives it). Off by default: the paper has no dropout.
        checkpoint: activation checkpointing, the same numbers for less memory: ``none``; ``norms`` keeps
            each residual block's input and first norm's output and rebuilds the rest in the backward pass (no
            convolution twice; :mod:`domadapt.nets.residual`); ``convs`` keeps each block's convolution outputs;
            ``blocks`` recomputes each residual block in the backward pass (one more forward pass of the blocks);
            ``nets`` also recomputes each call of ``M`` and of the generators as a whole (see
            :func:`~domadapt.nets.set_checkpointing`).
    """

    Context = MDIContext
    output_range = NONNEGATIVE  # the invariant image: self-abstraction ends in a ReLU, with no upper bound

    @dataclass
    class Config:
        ngf: int = bounded(64, min=1)
        nef: int = bounded(64, min=1)
        ndf: int = bounded(64, min=1)
        n_blocks: int = bounded(9, min=0)
        invariant_blocks: int = bounded(9, min=1)
        n_layers_d: int = bounded(3, min=1)
        invariant_channels: int = bounded(1, min=1)
        norm: Literal["instance", "batch", "none"] = "instance"
        init_gain: float = bounded(0.02, min=0.0)
        checkpoint: CheckpointLevel = "none"
        invariant_dropout: bool = False

    @classmethod
    def conformance_example(cls, workdir):
        """Nets a few channels wide, for the conformance kit."""
        return {"ngf": 4, "nef": 4, "ndf": 4, "n_blocks": 1, "invariant_blocks": 1, "n_layers_d": 1}

    renamed_nets = {"G_A": "G_IA", "G_B": "G_IB"}  # the names of checkpoints written before the rename

    def __init__(self, config=None, channels: int = 3):
        super().__init__(config, channels)
        c = self.config
        self.M = InvariantModel(channels, c.invariant_channels, c.nef, c.invariant_blocks, norm=c.norm,
                                use_dropout=c.invariant_dropout)
        self.G_IA = ResnetGenerator(c.invariant_channels, channels, c.ngf, norm=c.norm, n_blocks=c.n_blocks)
        self.G_IB = ResnetGenerator(c.invariant_channels, channels, c.ngf, norm=c.norm, n_blocks=c.n_blocks)
        self.D_A = NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm)
        self.D_B = NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm)
        for net in (self.M, self.G_IA, self.G_IB, self.D_A, self.D_B):
            init_weights(net, "normal", c.init_gain)
            set_checkpointing(net, c.checkpoint)

    @classmethod
    def check_image_size(cls, data, config):
        check_gan_image_size(data.image_size, config.n_layers_d)

    def generator_nets(self):
        return {"M": self.M, "G_IA": self.G_IA, "G_IB": self.G_IB}

    def discriminator_nets(self):
        return {"D_A": self.D_A, "D_B": self.D_B}

    def image_discriminators(self):
        return {"A": self.D_A, "B": self.D_B}

    def encode(self, x: torch.Tensor, domain: str) -> torch.Tensor:
        self.domain_letter(domain)
        return self.M(x)[0]

    def encoded_channels(self) -> int:
        return self.config.invariant_channels

    def visuals(self, ctx):
        # The paper's Fig. 3: the image of each domain, then the invariant image of each.
        label_a, label_b = input_labels(ctx.domains)
        return [VisualRow(ctx.x_a, MODEL_RANGE, label_a), VisualRow(ctx.x_b, MODEL_RANGE, label_b),
                VisualRow(ctx.y_a, NONNEGATIVE, "invariant A"), VisualRow(ctx.y_b, NONNEGATIVE, "invariant B")]
