"""Plain CycleGAN translation (Zhu et al., ICCV 2017): the translation baseline of the MDI paper's tables.

Two ResNet generators ``G_AB: A -> B`` and ``G_BA: B -> A`` and two 70x70 PatchGAN discriminators, with the
official architectures and N(0, 0.02) initialisation. ``encode`` translates images into the other domain; which
domain's images are translated is ``translate``: ``target`` (default; the MDI paper's protocol: references stay as
they are, queries are translated into the reference domain), ``source`` (source images are translated to look like
the target, the pixel-level adaptation protocol for classification), or ``both``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from ..config import bounded
from ..nets import CheckpointLevel, set_checkpointing, NLayerDiscriminator, ResnetGenerator, init_weights
from .base import (MODEL_RANGE, Method, TranslationContext, VisualRow, check_gan_image_size, input_labels,
                   net_output)


@dataclass(eq=False)
class CycleGANContext(TranslationContext):
    """Tensors of one CycleGAN step. ``x_ab = G_AB(x_a)``, ``x_aba = G_BA(x_ab)``, ``x_aa = G_BA(x_a)``."""

    x_ab = net_output("G_AB", "x_a", "``G_AB(x_a)``: the first batch translated into domain B.")
    x_ba = net_output("G_BA", "x_b", "``G_BA(x_b)``: the second batch translated into domain A.")
    x_aba = net_output("G_BA", "x_ab",
                       "``G_BA(x_ab)``: the first batch translated into B and back into A (the cycle).")
    x_bab = net_output("G_AB", "x_ba",
                       "``G_AB(x_ba)``: the second batch translated into A and back into B (the cycle).")
    x_aa = net_output("G_BA", "x_a",
                      "``G_BA(x_a)``: the first batch through the generator into its own domain A (identity mapping).")
    x_bb = net_output("G_AB", "x_b", "``G_AB(x_b)``: the second batch through the generator into its own domain B.")


class TwoWayTranslation:
    """The nets, ``encode``, ``encode_towards`` and ``visuals`` of a method with one translator per direction
    (``G_AB``, ``G_BA``), one image discriminator per domain (``D_A``, ``D_B``) and a ``translate`` option:
    CycleGAN's, and Pix2pixHD's."""

    def generator_nets(self):
        return {"G_AB": self.G_AB, "G_BA": self.G_BA}

    def discriminator_nets(self):
        return {"D_A": self.D_A, "D_B": self.D_B}

    def image_discriminators(self):
        return {"A": self.D_A, "B": self.D_B}

    def encode(self, x: torch.Tensor, domain: str) -> torch.Tensor:
        domain = self.domain_letter(domain)
        which = self.config.translate
        if which == "both" or (which == "source") == (domain == "A"):
            return self.G_AB(x) if domain == "A" else self.G_BA(x)
        return x

    def encode_towards(self, x: torch.Tensor, domain: str, reference: str) -> torch.Tensor:
        """Images of ``domain`` translated into the ``reference`` domain (the reference images themselves stay as
        they are): the paper's CycleGAN baseline for retrieval, queries translated into the map's domain."""
        domain, reference = self.domain_letter(domain), self.domain_letter(reference)
        if domain == reference:
            return x
        return self.G_AB(x) if domain == "A" else self.G_BA(x)

    def visuals(self, ctx):
        # The inputs, then each translated into the other domain.
        labels = (*input_labels(ctx.domains), "A→B translated", "B→A translated")
        tensors = (ctx.x_a, ctx.x_b, ctx.x_ab, ctx.x_ba)
        return [VisualRow(t, MODEL_RANGE, label) for t, label in zip(tensors, labels)]


class CycleGANMethod(TwoWayTranslation, Method):
    """CycleGAN with the official ResNet generator and PatchGAN discriminator.

    ``checkpoint`` (``none`` / ``norms`` / ``convs`` / ``blocks`` / ``nets``) is activation checkpointing as in
    :class:`MDIMethod`.
    """

    Context = CycleGANContext
    output_range = MODEL_RANGE  # translations end in a tanh; untranslated images are inputs in [-1, 1]

    @dataclass
    class Config:
        ngf: int = bounded(64, min=1)
        ndf: int = bounded(64, min=1)
        n_blocks: int = bounded(9, min=0)
        n_layers_d: int = bounded(3, min=1)
        norm: Literal["instance", "batch", "none"] = "instance"
        init_gain: float = bounded(0.02, min=0.0)
        checkpoint: CheckpointLevel = "none"
        translate: Literal["target", "source", "both"] = "target"

    @classmethod
    def conformance_example(cls, workdir):
        """Nets a few channels wide, for the conformance kit."""
        return {"ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 1}

    def __init__(self, config=None, channels: int = 3):
        super().__init__(config, channels)
        c = self.config
        self.G_AB = ResnetGenerator(channels, channels, c.ngf, norm=c.norm, n_blocks=c.n_blocks)
        self.G_BA = ResnetGenerator(channels, channels, c.ngf, norm=c.norm, n_blocks=c.n_blocks)
        self.D_A = NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm)
        self.D_B = NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm)
        for net in (self.G_AB, self.G_BA, self.D_A, self.D_B):
            init_weights(net, "normal", c.init_gain)
            set_checkpointing(net, c.checkpoint)

    @classmethod
    def check_image_size(cls, data, config):
        check_gan_image_size(data.image_size, config.n_layers_d)
