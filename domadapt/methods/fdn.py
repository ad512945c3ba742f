"""FDN: the feature disentanglement network of Tang et al., "Adversarial feature disentanglement for place
recognition across changing appearance" (ICRA 2020; reference code dawnos/fdn-pr).

An autoencoder whose encoder splits an image into a *place code* (what is there; the place recognition descriptor)
and an *appearance code* (how it looks: season, light, sensor), decoded back to the image from both. Two
discriminators look at codes, not images, and belong to no domain:

* the appearance-compatibility discriminator ``D_app`` tells a place code with its own image's appearance code
  (real) from a place code with an appearance code of the other domain of the pair (fake): when the autoencoder
  fools it, the place code carries nothing of the appearance;
* the place-domain discriminator ``D_place`` tells two place codes of one domain (real) from two of different
  domains (fake): when it is fooled, place codes of all domains share one distribution.

The objective is the recipe's losses: ``reconstruction`` (pixel L2, the conference version) or ``perceptual``
(features of a frozen backbone, the journal version), ``appearance_compat`` and ``place_domain``; the autoencoder's
adversarial terms use flipped targets. One model serves any number of domains with no per-domain parameter: every
training step takes two of the recipe's domains (:mod:`domadapt.data.unaligned`), and no domain label enters a net.

Architectures (``arch``): ``pr``, the reference code's place recognition nets at 128 x 128 (a 64 x 8 x 8 place code,
an 8-d appearance code; :mod:`domadapt.nets.fdn`); ``mnist`` and ``linear``, the reference code's nets of its two
toy validations (:mod:`domadapt.nets.fdn_small`). ``encode`` gives the place code.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from ..config import bounded
from ..data.transforms import size_hw
from ..nets.fdn import (AppearanceCompatibilityDiscriminator, AppearanceEncoder, FDNDecoder, LNAffine,
                        PairDiscriminator, PlaceDomainDiscriminator, PlaceEncoder)
from .base import MODEL_RANGE, UNBOUNDED, Context, Method, VisualRow, input_labels, item_of


@dataclass(eq=False)
class FDNContext(Context):
    """Tensors of one FDN step: place codes ``p_a``, ``p_b`` and appearance codes ``a_a``, ``a_b`` of the pair's two
    batches; reconstructions ``rec_a = dec(p_a, a_a)``, ``rec_b``; and the swaps ``swap_ab = dec(p_a, a_b)`` (the
    first batch's places in the second's appearance) and ``swap_ba``, for the sample grids."""

    @functools.cached_property
    def _codes(self) -> tuple[torch.Tensor, ...]:
        # Both batches in one pass: instance norm (and layer norm) are per sample, so nothing is mixed.
        n = self.x_a.shape[0]
        place, appearance = self.method.encode_codes(torch.cat([self.x_a, self.x_b]))
        return place[:n], place[n:], appearance[:n], appearance[n:]

    p_a = item_of("_codes", 0, "``enc_place(x_a)``: the place code of the first batch (what is there; the retrieval "
                               "descriptor).")
    p_b = item_of("_codes", 1, "``enc_place(x_b)``: the place code of the second batch.")

    a_a = item_of("_codes", 2, "``enc_app(x_a)``: the appearance code of the first batch (``appearance_dim`` values "
                               "per image).")
    a_b = item_of("_codes", 3, "``enc_app(x_b)``: the appearance code of the second batch.")

    @functools.cached_property
    def _rec(self) -> tuple[torch.Tensor, torch.Tensor]:
        n = self.x_a.shape[0]
        rec = self.method.decode(torch.cat([self.p_a, self.p_b]), torch.cat([self.a_a, self.a_b]))
        return rec[:n], rec[n:]

    rec_a = item_of("_rec", 0, "``dec(p_a, a_a)``: the first batch reconstructed from its own codes.")
    rec_b = item_of("_rec", 1, "``dec(p_b, a_b)``: the second batch reconstructed from its own codes.")

    @functools.cached_property
    def swap_ab(self) -> torch.Tensor:
        """``dec(p_a, a_b)``: the first batch's places in the second batch's appearance."""
        return self.method.decode(self.p_a, self.a_b)

    @functools.cached_property
    def swap_ba(self) -> torch.Tensor:
        """``dec(p_b, a_a)``: the second batch's places in the first batch's appearance."""
        return self.method.decode(self.p_b, self.a_a)


class StandardisedPairs(PairDiscriminator):
    """A pair discriminator that sees its two codes standardised: each channel minus its mean and divided by its
    standard deviation, both over every code of the call (the first and the second codes of all its pairs, real and
    fake alike, so the statistics give neither away) and the code's grid. No parameters of its own."""

    def __init__(self, net: nn.Module, eps: float = 1e-5):
        super().__init__()
        self.net = net
        self.eps = eps

    def stack(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """The wrapped net's input, from the standardised codes."""
        both = torch.cat((first, second))
        dims = [0, *range(2, both.ndim)]
        mean = both.mean(dims, keepdim=True)
        std = both.std(dims, keepdim=True).clamp_min(self.eps)
        return self.net.stack((first - mean) / std, (second - mean) / std)

    def predict(self, stacked: torch.Tensor) -> torch.Tensor:
        return self.net.predict(stacked)


class FDNMethod(Method):
    """Place and appearance encoders, a decoder, and the two code discriminators.

    Config:
        arch: ``pr`` (place recognition, the reference code's 128 x 128 nets), ``mnist`` (its colored-MNIST toy
            nets, 28 x 28), ``linear`` (its linear-Gaussian toy: each image flattened to a vector, linear maps).
        base: width of the ``pr`` nets (64 in the reference code).
        place_channels: channels of the ``pr`` place code (64), or the length of the ``linear`` place code.
        appearance_dim: length of the appearance code (8 for ``pr``; the ``linear`` toy's 5).
        ln_affine: the ``pr`` nets' layer norm: ``channel`` (a scale per channel, the paper's layer norm) or
            ``scalar`` (one scale per norm, as the reference code builds it; docs/fidelity.md).
        place_domain_inputs: what ``D_place`` sees: ``raw`` place codes (the paper and the reference code) or
            ``standardised`` ones, each channel by its mean and standard deviation over the judged batch and the
            code's grid (:class:`StandardisedPairs`; an extension, not in the paper). On a trained colored-digit
            run's frozen codes a fresh ``D_place`` stays at the chance loss 0.250 on raw codes and reaches 0.185
            on standardised ones: the colour the place code keeps lies in directions of small variance.
    """

    Context = FDNContext
    domain_count = (2, None)
    # The place code is a feature map of no fixed scale (non-negative for 'pr' and 'mnist', signed for 'linear'),
    # with place_channels channels: not an image, so extract refuses it unless it has 1 or 3 channels.
    output_range = UNBOUNDED

    @dataclass
    class Config:
        arch: Literal["pr", "mnist", "linear"] = "pr"
        base: int = bounded(64, min=1)
        place_channels: int = bounded(64, min=1)
        appearance_dim: int = bounded(8, min=1)
        ln_affine: LNAffine = "channel"
        place_domain_inputs: Literal["raw", "standardised"] = "raw"

    @classmethod
    def conformance_example(cls, workdir):
        """The colored-digit toy nets with small codes (28 x 28 images), for the conformance kit; the place
        recognition nets are checked against the reference code's in tests/test_fdn_nets.py."""
        return {"arch": "mnist", "place_channels": 4, "appearance_dim": 2}

    takes_image_size = True

    def __init__(self, config=None, channels: int = 3, image_size=None):
        super().__init__(config, channels)
        c = self.config
        if c.arch == "pr":
            self.enc_place = PlaceEncoder(channels, c.base, c.place_channels)
            self.enc_app = AppearanceEncoder(channels, c.base, c.appearance_dim)
            self.dec = FDNDecoder(channels, c.base, c.place_channels, c.appearance_dim, c.ln_affine)
            self.D_app = AppearanceCompatibilityDiscriminator(c.place_channels, c.appearance_dim, c.ln_affine)
            self.D_place = PlaceDomainDiscriminator(c.place_channels, c.ln_affine)
        else:
            from ..nets import fdn_small

            self.enc_place, self.enc_app, self.dec, self.D_app, self.D_place = fdn_small.build(
                c.arch, channels=channels, image_size=image_size, place_dim=c.place_channels,
                appearance_dim=c.appearance_dim)
        if c.place_domain_inputs == "standardised":
            self.D_place = StandardisedPairs(self.D_place)

    @classmethod
    def check_image_size(cls, data, config):
        h, w = size_hw(data.image_size)
        if config.arch == "pr" and (h % 128 or w % 128):
            raise ValueError(f"image_size {data.image_size}: the 'pr' nets need height and width in multiples of "
                             f"128 (the place code is 1/16 of the image and its discriminator halves it three "
                             f"times); the reference code trains at 128")
        if config.arch == "mnist" and (h, w) != (28, 28):
            raise ValueError(f"image_size {data.image_size}: the 'mnist' nets take 28 x 28 images")

    def generator_nets(self):
        return {"enc_place": self.enc_place, "enc_app": self.enc_app, "dec": self.dec}

    def discriminator_nets(self):
        return {"D_app": self.D_app, "D_place": self.D_place}

    def encode_codes(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(place code, appearance code) of images in [-1, 1]."""
        return self.enc_place(x), self.enc_app(x)

    def encode(self, x: torch.Tensor, domain: str) -> torch.Tensor:
        """The place code; the same for every domain (``domain`` is not used: no domain label enters a net)."""
        return self.enc_place(x)

    def encode_appearance(self, x: torch.Tensor) -> torch.Tensor:
        """The appearance code (N, ``appearance_dim``, 1, 1)."""
        return self.enc_app(x)

    def decode(self, place: torch.Tensor, appearance: torch.Tensor) -> torch.Tensor:
        """The image of a place code in an appearance (any place code with any appearance code)."""
        return self.dec(place, appearance)

    def encoded_channels(self) -> int:
        return self.config.place_channels

    def visuals(self, ctx):
        # Inputs of the pair, their reconstructions, then each batch's places in the other's appearance. The
        # decoded images are shown on the inputs' scale, [-1, 1]: the 'pr' decoder ends in a tanh, the toy ones
        # do not, and there values past the inputs' range saturate rather than restretching each image (which
        # would hide a reconstruction of the wrong brightness).
        labels = (*input_labels(ctx.domains), "reconstructed A", "reconstructed B", "place A, appearance B",
                  "place B, appearance A")
        tensors = (ctx.x_a, ctx.x_b, ctx.rec_a, ctx.rec_b, ctx.swap_ab, ctx.swap_ba)
        return [VisualRow(t, MODEL_RANGE, label) for t, label in zip(tensors, labels)]
