"""SBADA-GAN: symmetric bi-directional adaptive GAN (Russo, Carlucci, Tommasi and Caputo, "From source to target
and back: symmetric bi-directional adaptive GAN", CVPR 2018), after the official Keras code (engharat/SBADAGAN:
``main.py``, ``models.py``, ``data_utils.py``, ``image_history_buffer.py`` and the run of ``Mnist_to_MnistM.ipynb``;
the plugin is named ``sbadagan``).

Six networks: two noise-conditioned generators, ``G_st`` (source to target-like) and ``G_ts`` (target to
source-like); two discriminators, ``D_t`` (target images against ``G_st``'s) and ``D_s`` (source images against
``G_ts``'s); the target classifier ``C_t`` (the task's head), trained on source images made target-like; the source
classifier ``C_s``, trained on the real source images. With ``z`` noise drawn per image, ``ℓ`` the least-squares GAN
criterion (``ℓ(p, real) = mean (p - 1)^2``, ``ℓ(p, fake) = mean p^2`` over the patch map; the official
``loss='mse'`` with targets 1 and 0; ``gan_mode: vanilla`` the binary cross-entropy on logits), ``CE`` the softmax
cross-entropy, ``x̃_t = G_st(x_s, z_1)``, ``x̃_s = G_ts(x_t, z_2)`` and ``x̂_s = G_ts(x̃_t, z_3)`` (the source image
sent to the target and back):

    L_head = CE(C_t(x̃_t), y_s)                                          [+ λ_self L_self, self_label: target]
    L_Cs   = CE(C_s(x_s), y_s) + λ_cc L_cc                               [+ λ_self L_self, self_label: source]
    L_G    = λ_gan (ℓ(D_t(x̃_t), real) + ℓ(D_s(x̃_s), real)) + λ_cls CE(C_t(x̃_t), y_s) + λ_cc L_cc + λ_sem L_sem
             + λ_rec (|G_ts(x̃_t, z_3) - x_s|² + |G_st(x̃_s, z_4) - x_t|²)
    L_D    = ℓ(D_t(x_t), real) + ℓ(D_t(P_t(x̃_t)), fake) + ℓ(D_s(x_s), real) + ℓ(D_s(P_s(x̃_s)), fake)

    L_cc   = CE(C_s(G_ts(sg(x̃_t), z_3)), y_s)                   the class consistency loss
    L_sem  = CE(C_s(x̃_s), argmax C_s(x̃_s))                      the semantic (official "autolabelling") loss

``sg`` stops the gradient (the official freezes ``G_st`` in the class consistency model; ``consistency_both: true``
lets it through); ``CE`` against the labels ``y_s`` is the task's supervised loss (``HeadSpec.supervised``); ``P_t``,
``P_s`` are image pools (``pool_size``; 0: the current fakes); the fakes are detached for ``L_D``. Each loss moves
only its own group's parameters (``HeadTraining.step_groups``): ``L_head`` the head (the ``head`` group, the task's
optimiser), ``L_Cs`` ``C_s`` (``source_classifier``), ``L_G`` the two generators (``generators``; its classifier
terms reach ``G_st`` through ``C_t``, ``G_ts`` through ``C_s``, neither classifier moving), ``L_D`` the two
discriminators (``discriminators``). All come from one forward state per step. Logged per step: ``supervised``
(``C_t``'s loss), ``source``, ``g_gan_st``, ``g_gan_ts``, ``consistency``, ``semantic``, ``reconstruction`` (when on),
``d_t``, ``d_s``, ``d``, ``self_label_applied``, ``self_label_share`` (the share of confident target images) and
``self_label`` (the term, on the steps that have one).

**Self-labelling** (from step ``round(self_label_after · steps)`` on, ``self_label`` ``source`` by default): the
labeller, run in eval mode under no gradient, gives each target image a pseudo-label ``ŷ_t`` (its argmax) and a
confidence (its softmax maximum); only the images of confidence at least ``self_label_threshold`` count, ``M`` of
them (no term while ``M = 0``):

* ``source``: ``L_self = CE_M(C_s(x̃_s), ŷ_t)`` with ``ŷ_t`` from ``C_t(x_t)``: the source classifier learns the
  target images brought to the source domain, labelled by the target classifier (``C_s`` only).
* ``target``: ``L_self = CE_M(C_t(x_t), ŷ_t)`` with ``ŷ_t`` from ``C_s(G_ts(x_t))``: the head learns the real target
  images, labelled in the source domain (the head only).
* ``none``: no self-labelling.

**Prediction** (:class:`FusedPredictor`): the two classifiers' softmax outputs on a target image combined,
``p = w · softmax(C_s(G_ts(x, 0))) + (1 - w) · softmax(C_t(x))``, ``w`` = ``fusion_weight`` (0.5: their mean; 0: the
head alone; 1: ``C_s`` on the translated image alone), returned as ``log p`` (computed by ``logsumexp``, finite).
On source images (``source_predictor``, the task's check of the source classes) the same fusion from the source
side: ``w · softmax(C_s(x)) + (1 - w) · softmax(C_t(G_st(x, 0)))``.

**Networks.** The generators are the official ``generator_google_mnistM`` (:class:`NoiseGenerator`): the noise
``z ~ N(0, noise_scale²)`` of ``noise_dim`` dimensions through a linear layer to ``noise_channels`` maps of the
image's size and a ReLU, concatenated to the image; conv 3x3 ``ngf`` - ReLU; ``n_blocks`` residual blocks (conv 3x3 -
norm - ReLU - conv 3x3 - norm, added to the block's input, ReLU); conv 1x1 to the image's channels; ``tanh``. All
at full resolution, so any image size works. The discriminators are the engine's PatchGAN
(:class:`~domadapt.nets.NLayerDiscriminator`, ``n_layers_d`` stride-2 layers, ``norm``). ``C_s`` is a copy of the
head's architecture with its parameters re-initialised (``reset_parameters`` of every module that has one).

The official values (``Mnist_to_MnistM.ipynb``'s options; ``main.py``; ``data_utils.get_optimizer``), the defaults:

* Generators and discriminators: Adam, lr 1e-4 (``lr_G`` = ``lr_D``), β1 0.5 (``get_optimizer``), β2 0.999 (Keras'
  default); the classifiers: SGD, lr 0.01, no momentum (``build_opt``'s ``_opt_C``); L2 ``wd`` 1e-5 on every layer's
  kernel (Keras ``l2(1e-5)``, whose gradient ``2 · 1e-5 · w`` is ``weight_decay`` 2e-5 here, on every parameter of
  the generators, discriminators and ``C_s``).
* ``noise_dim`` 100, ``noise_scale`` 0.5 (``sample_noise``: normal, that standard deviation), ``noise_channels``
  5 (``Dense(5*s*s)``), ``ngf`` 64, 4 residual blocks, he-normal convolutions (Glorot for the noise projection);
  the discriminators' convolutions N(0, 0.02) and BatchNorm (``norm: batch``).
* ``class_weight`` 1 (``generator_class_weight``: ``C_t``'s loss into ``G_st``), ``reconstClass`` 1
  (``consistency_weight``), ``rec`` off (``reconstruction_weight`` 0; ``reconst_w`` 1 when it is on, a mean
  squared error), the autolabelling term weight 1 (``semantic_weight``), the GAN terms weight 1.
* Batches of 32, 100 epochs of 1000 iterations, constant learning rates, images in [-1, 1]; MNIST and USPS at 28 x 28
  (``load_mnist``, ``load_usps``), the SVHN settings at 32 x 32. These are the options of the stored run, MNIST to
  MNIST-M; the repository holds no MNIST <-> USPS run settings, so the same values serve there.
* The classifiers (``classificator_google_mnistM``: conv 5x5 32 - pool - conv 5x5 48 - pool - fc 100 - fc 100 - fc
  ``K``) are the task's head here and ``C_s`` its re-initialised copy.

Where this differs from the official code:

* Update order: the official iteration is sequential (per direction: ``D`` on real, ``D`` on fakes, the
  generator against the updated ``D``, the generator through its classifier; then the class consistency model
  (Adam 1e-4, β1 0.5, for ``G_ts`` and ``C_s``), then ``C_t`` and ``C_s``), each step on fresh noise. Here every loss
  is computed from one forward state and the groups step together; the class consistency term steps ``C_s`` with
  ``C_s``'s own optimiser (SGD 0.01) rather than the official Adam of the reconstruction model.
* The discriminators: the official ``discriminator_dcgan_doubled`` (conv 3x3 stride 2, 64 and 128 filters at 28 or
  32 pixels, BatchNorm, LeakyReLU 0.2, conv 3x3 to one map, a global average) also has an auxiliary softmax
  class head on its trunk (``disc_type: nclass_disc``), trained on ``G_st``'s images (``D_t``) or the source images
  (``D_s``) with the source labels; here the engine's PatchGAN (``n_layers_d`` 2 gives two stride-2 layers as at 28
  pixels), its least-squares loss over the patch map, and no class head.
* The pool: the official ``ImageHistoryBuffer`` holds ``int(1.5 · 32)`` = 48 images but every step's full batch
  overwrites its first 32, so the discriminators see the current fakes: ``pool_size`` 0 (the CycleGAN pool of
  ``pool_size`` images where set). The official trains each discriminator alone for 500 iterations before the loop
  (``pretrain_disc``): not done here.
* Self-labelling: the stored code has no pseudo-labelled classifier training (its "autolabelling" is
  ``L_sem``, a term of ``G_ts`` through the frozen ``C_s``, always on). The paper's self-labelling with the target
  classifier's confident pseudo-labels after a warm-up could not be checked against its text (only the abstract is
  stored): ``self_label``, ``self_label_after`` (0.5) and ``self_label_threshold`` (0.9) are this module's choices.
* Fusion: the official test (``testing_class_accuracy``) prints the accuracy of ``x · C_s(G_ts(x_t)) + (1 - x) ·
  C_t(x_t)`` for ``x`` in 0, 0.1, ..., 1 on the labelled target test set, choosing nothing; here ``fusion_weight``
  is fixed beforehand (0.5, the mean), since target labels are never read. The official draws fresh noise for the
  test translation; the predictor uses the noise's mean, zero, so it is deterministic.
* Optimisers: the head (``C_t``) keeps the task's optimiser; ``source_optimizer: task`` gives ``C_s`` the same
  settings instead of the official SGD.
* Domains must have the same channels (``C_s`` is a copy of the head); the official maps one-channel MNIST to
  three-channel MNIST-M. Where the task gives ``HeadSpec.value_range`` the generators' ``tanh`` is mapped from
  [-1, 1] to it; a ``None`` range (a learner's encodings) drops the ``tanh``.

Randomness: the networks are initialised under a seed drawn from ``HeadBatch.generator`` at setup (the global
generator is left as it was), the pools are seeded from it, and the noise of every step is drawn from it, so the
same seed gives the same head; dropout in the nets draws from the global generator that the head training seeds.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Callable, Literal

import torch
import torch.nn.functional as F
from torch import nn

from ..adaptation import HeadAdaptation, OptimizerGroup
from ..config import bounded
from ..losses.adversarial import gan_loss
from ..nets import NLayerDiscriminator, init_weights
from ..nets.cyclegan import get_norm_layer
from .cycada import PoolState

__all__ = ["SBADAGAN", "NoiseGenerator", "FusedPredictor", "discriminator_side", "reset_parameters",
           "class_consistency_loss", "semantic_loss", "self_label_loss"]


class _ResidualBlock(nn.Module):
    """conv 3x3 - norm - ReLU - conv 3x3 - norm, added to the input, then ReLU (the official generator's block)."""

    def __init__(self, width: int, norm: str):
        super().__init__()
        norm_layer = get_norm_layer(norm)
        self.body = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), norm_layer(width), nn.ReLU(),
                                  nn.Conv2d(width, width, 3, padding=1), norm_layer(width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + x)


class NoiseGenerator(nn.Module):
    """A noise-conditioned image-to-image generator (the official ``generator_google_mnistM``; see the module
    docstring): ``forward(x, z)`` maps images ``(N, channels, H, W)`` and noise ``(N, noise_dim)`` to images of the
    same shape, ``tanh`` mapped to ``value_range`` (``None``: no ``tanh``)."""

    def __init__(self, channels: int, size: tuple[int, int], ngf: int = 64, n_blocks: int = 4,
                 noise_dim: int = 100, noise_channels: int = 5, norm: str = "batch",
                 value_range: tuple[float, float] | None = (-1.0, 1.0)):
        super().__init__()
        self.size = (int(size[0]), int(size[1]))
        self.noise_dim = int(noise_dim)
        self.noise_channels = int(noise_channels) if noise_dim > 0 else 0
        self.project = (nn.Linear(self.noise_dim, self.noise_channels * self.size[0] * self.size[1])
                        if self.noise_channels > 0 else None)
        self.stem = nn.Sequential(nn.Conv2d(channels + self.noise_channels, ngf, 3, padding=1), nn.ReLU())
        self.blocks = nn.Sequential(*[_ResidualBlock(ngf, norm) for _ in range(n_blocks)])
        self.out = nn.Conv2d(ngf, channels, 1)
        self.value_range = tuple(float(v) for v in value_range) if value_range is not None else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight)  # Keras he_normal
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)  # Keras Dense's glorot_uniform
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        if self.project is not None:
            if z is None:
                z = x.new_zeros(x.shape[0], self.noise_dim)
            maps = F.relu(self.project(z.to(x.dtype))).view(x.shape[0], self.noise_channels, *self.size)
            x = torch.cat((x, maps.to(x.dtype)), 1)
        y = self.out(self.blocks(self.stem(x)))
        if self.value_range is None:
            return y
        y = torch.tanh(y)
        if self.value_range == (-1.0, 1.0):
            return y
        lo, hi = self.value_range
        return lo + (y + 1.0) * ((hi - lo) / 2.0)


def discriminator_side(side: int, n_layers: int) -> int:
    """The side of the PatchGAN's output map for an input side (kernel 4, padding 1: ``n_layers`` stride-2 layers,
    then two stride-1 layers); at most 0 means the input is too small."""
    for _ in range(n_layers):
        side = (side - 2) // 2 + 1
    return side - 2


def reset_parameters(net: nn.Module) -> nn.Module:
    """Re-initialise ``net`` in place: ``reset_parameters()`` of every module that has one (PyTorch's default
    initialisation). Returns ``net``."""
    for m in net.modules():
        reset = getattr(m, "reset_parameters", None)
        if callable(reset):
            reset()
    return net


def class_consistency_loss(source_classifier: nn.Module, back: torch.Tensor, labels: torch.Tensor,
                           loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] = F.cross_entropy
                           ) -> torch.Tensor:
    """``CE(C_s(G_ts(G_st(x_s))), y_s)``: the source image sent to the target and back (``back``) keeps its class
    (``loss``: the criterion, the task's supervised loss in training)."""
    return loss(source_classifier(back).float(), labels)


def semantic_loss(logits: torch.Tensor) -> torch.Tensor:
    """``CE(C_s(G_ts(x_t)), argmax C_s(G_ts(x_t)))`` from ``C_s``'s logits on the translated target images (the
    official autolabelling: the labels under no gradient)."""
    logits = logits.float()
    return F.cross_entropy(logits, logits.detach().argmax(1))


def self_label_loss(logits: torch.Tensor, labeller_logits: torch.Tensor, threshold: float
                    ) -> tuple[torch.Tensor | None, float]:
    """The cross-entropy of ``logits`` against the labeller's argmax over the samples whose labeller softmax maximum
    is at least ``threshold`` (``None`` when there are none), and the share of such samples."""
    with torch.no_grad():
        confidence, pseudo = F.softmax(labeller_logits.float(), 1).max(1)
        keep = confidence >= threshold
    share = float(keep.float().mean()) if keep.numel() else 0.0
    if not bool(keep.any()):
        return None, share
    return F.cross_entropy(logits.float()[keep], pseudo[keep]), share


class FusedPredictor(nn.Module):
    """The scored network: ``log(w · softmax(C_s(G_ts(x, 0))) + (1 - w) · softmax(C_t(x)))`` (see the module
    docstring); ``w`` = 0 is the head alone, 1 the source classifier on the translated image alone."""

    def __init__(self, head: nn.Module, translator: nn.Module, source_classifier: nn.Module, weight: float):
        super().__init__()
        self.head = head
        self.translator = translator
        self.source_classifier = source_classifier
        self.weight = float(weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = self.weight
        if w <= 0.0:
            return F.log_softmax(self.head(x).float(), 1)
        log_s = F.log_softmax(self.source_classifier(self.translator(x)).float(), 1)
        if w >= 1.0:
            return log_s
        log_t = F.log_softmax(self.head(x).float(), 1)
        return torch.logsumexp(torch.stack((log_s + math.log(w), log_t + math.log(1.0 - w))), 0)


def _number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float))


class SBADAGAN(HeadAdaptation):
    """SBADA-GAN: generators both ways with their discriminators, the head learning the target-like source images,
    a source classifier with class consistency and self-labelling; the two classifiers' outputs fused."""

    needs_features = False  # the head's logits only

    @dataclass
    class Config:
        """Options of ``sbadagan`` (the official code's values by default; see the module docstring).

        Attributes:
            ngf: the generators' width (64).
            n_blocks: their residual blocks (4).
            noise_dim: the noise's dimensions (100; 0: deterministic generators).
            noise_channels: the noise maps concatenated to the image (5).
            noise_scale: the noise's standard deviation (0.5).
            ndf: the discriminators' first width (64).
            n_layers_d: their stride-2 layers (2).
            norm: the generators' and discriminators' norm (``batch``; ``instance`` or ``none``).
            gan_mode: ``lsgan`` (the official mean squared error) or ``vanilla``.
            lr, beta1: the generators' and discriminators' Adam (1e-4, 0.5; β2 0.999).
            weight_decay: L2 on the generators, discriminators and ``C_s`` (2e-5: the official ``l2(1e-5)``).
            source_optimizer: ``C_s``'s optimiser: ``official`` (SGD, ``source_lr``, no momentum) or ``task`` (the
                head's settings).
            source_lr: its learning rate with ``official`` (0.01).
            gan_weight: λ_gan on both generators' GAN terms (1).
            generator_class_weight: λ_cls, the head's loss on ``G_st``'s images in ``G_st``'s loss (1: the
                official ``class_weight``).
            consistency_weight: λ_cc on the class consistency loss (1: the official ``reconstClass``).
            consistency_both: let the class consistency loss reach ``G_st`` too (off: the official freezes it).
            semantic_weight: λ_sem on the semantic (autolabelling) loss of ``G_ts`` (1).
            reconstruction_weight: λ_rec on the pixel reconstruction of both cycles (0: the official ``rec`` off).
            self_label: who learns from pseudo-labels: ``source`` (``C_s`` on ``G_ts(x_t)``, labelled by the head),
                ``target`` (the head on ``x_t``, labelled by ``C_s(G_ts(x_t))``) or ``none``.
            self_label_weight: λ_self (1).
            self_label_after: the share of the steps before self-labelling starts (0.5; 1: never).
            self_label_threshold: the least softmax maximum of the labeller for a pseudo-label to count (0.9).
            pool_size: past fakes kept per discriminator (0: the current ones, as the official buffer in effect).
            fusion_weight: ``w``, the source classifier's share of the fused prediction (0.5).
        """

        ngf: int = bounded(64, min=1)
        n_blocks: int = bounded(4, min=0)
        noise_dim: int = bounded(100, min=0)
        noise_channels: int = bounded(5, min=0)
        noise_scale: float = bounded(0.5, min=0.0)
        ndf: int = bounded(64, min=1)
        n_layers_d: int = bounded(2, min=1)
        norm: Literal["batch", "instance", "none"] = "batch"
        gan_mode: Literal["lsgan", "vanilla"] = "lsgan"
        lr: float = bounded(1e-4, min=0.0, min_exclusive=True)
        beta1: float = bounded(0.5, min=0.0, max=1.0)
        weight_decay: float = bounded(2e-5, min=0.0)
        source_optimizer: Literal["official", "task"] = "official"
        source_lr: float = bounded(0.01, min=0.0, min_exclusive=True)
        gan_weight: float = bounded(1.0, min=0.0)
        generator_class_weight: float = bounded(1.0, min=0.0)
        consistency_weight: float = bounded(1.0, min=0.0)
        consistency_both: bool = False
        semantic_weight: float = bounded(1.0, min=0.0)
        reconstruction_weight: float = bounded(0.0, min=0.0)
        self_label: Literal["source", "target", "none"] = "source"
        self_label_weight: float = bounded(1.0, min=0.0)
        self_label_after: float = bounded(0.5, min=0.0, max=1.0)
        self_label_threshold: float = bounded(0.9, min=0.0, max=1.0)
        pool_size: int = bounded(0, min=0)
        fusion_weight: float = bounded(0.5, min=0.0, max=1.0)

        def check(self) -> None:
            for name, least in (("ngf", 1), ("n_blocks", 0), ("noise_dim", 0), ("noise_channels", 0), ("ndf", 1),
                                ("n_layers_d", 1), ("pool_size", 0)):
                value = getattr(self, name)
                if isinstance(value, bool) or not isinstance(value, int) or value < least:
                    raise ValueError(f"{name} is {value!r}; expected an integer of at least {least}")
            for name, allowed in (("norm", ("batch", "instance", "none")), ("gan_mode", ("lsgan", "vanilla")),
                                  ("source_optimizer", ("official", "task")),
                                  ("self_label", ("source", "target", "none"))):
                value = getattr(self, name)
                if value not in allowed:
                    raise ValueError(f"{name} is {value!r}; expected one of {', '.join(map(repr, allowed))}")
            for name in ("noise_scale", "weight_decay", "gan_weight", "generator_class_weight",
                         "consistency_weight", "semantic_weight", "reconstruction_weight", "self_label_weight"):
                value = getattr(self, name)
                if not _number(value) or not value >= 0:
                    raise ValueError(f"{name} is {value!r}; expected a number of at least 0")
            for name in ("lr", "source_lr"):
                value = getattr(self, name)
                if not _number(value) or not value > 0:
                    raise ValueError(f"{name} is {value!r}; expected a positive learning rate")
            if not _number(self.beta1) or not 0.0 <= self.beta1 < 1.0:
                raise ValueError(f"beta1 is {self.beta1!r}; expected a number within [0, 1)")
            for name, what in (("self_label_after", "a share of the steps"),
                               ("self_label_threshold", "a probability"), ("fusion_weight", "a weight")):
                value = getattr(self, name)
                if not _number(value) or not 0.0 <= value <= 1.0:
                    raise ValueError(f"{name} is {value!r}; expected {what} within [0, 1]")
            if not isinstance(self.consistency_both, bool):
                raise ValueError(f"consistency_both is {self.consistency_both!r}; expected true or false")

    def __init__(self, config=None):
        super().__init__(config)
        self.config.check()

    # -- setup -------------------------------------------------------------------------------------------------------

    def setup(self, head, spec, batch):
        super().setup(head, spec, batch)
        c = self.config
        xs, xt = batch.source, batch.target
        if xs.dim() != 4 or xt.dim() != 4:
            raise ValueError(f"sbadagan translates images (N, C, H, W); got source {tuple(xs.shape)}, target "
                             f"{tuple(xt.shape)}")
        if tuple(xs.shape[1:]) != tuple(xt.shape[1:]):
            raise ValueError(f"sbadagan translates between domains of the same channels and size; source images "
                             f"are {tuple(xs.shape[1:])}, target images {tuple(xt.shape[1:])}")
        channels, height, width = (int(v) for v in xs.shape[1:])
        if discriminator_side(min(height, width), c.n_layers_d) < 1:
            raise ValueError(f"sbadagan: images of {height}x{width} are too small for n_layers_d {c.n_layers_d}; "
                             f"lower n_layers_d")
        seed = int(torch.randint(0, 2 ** 62, (1,), generator=batch.generator))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.G_st, self.G_ts = (NoiseGenerator(channels, (height, width), c.ngf, c.n_blocks, c.noise_dim,
                                                   c.noise_channels, c.norm, spec.value_range) for _ in range(2))
            self.D_t = init_weights(NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm), "normal", 0.02)
            self.D_s = init_weights(NLayerDiscriminator(channels, c.ndf, c.n_layers_d, norm=c.norm), "normal", 0.02)
            self.C_s = reset_parameters(copy.deepcopy(head))
        for p in self.C_s.parameters():
            p.requires_grad_(True)
        self.pool_t = PoolState(c.pool_size, seed + 1)
        self.pool_s = PoolState(c.pool_size, seed + 2)

    def groups(self, head):
        c = self.config
        out = super().groups(head)
        betas = (float(c.beta1), 0.999)
        out["generators"] = OptimizerGroup(list(self.G_st.parameters()) + list(self.G_ts.parameters()), "adam",
                                           c.lr, betas, weight_decay=c.weight_decay)
        out["discriminators"] = OptimizerGroup(list(self.D_t.parameters()) + list(self.D_s.parameters()), "adam",
                                               c.lr, betas, weight_decay=c.weight_decay)
        params = list(self.C_s.parameters())
        if c.source_optimizer == "task":
            out["source_classifier"] = OptimizerGroup(params, **self.spec.optimizer)
        else:
            out["source_classifier"] = OptimizerGroup(params, "sgd", c.source_lr, weight_decay=c.weight_decay,
                                                      momentum=0.0)
        return out

    # -- steps -------------------------------------------------------------------------------------------------------

    def self_label_step(self, steps: int) -> int:
        """The first step with self-labelling in a training of ``steps`` steps."""
        return round(self.config.self_label_after * steps)

    def noise(self, count: int, batch) -> torch.Tensor:
        """``count`` noise vectors ``N(0, noise_scale²)`` from the batch's generator, on the batch's device."""
        c = self.config
        z = torch.randn((count, c.noise_dim), generator=batch.generator) * c.noise_scale
        return z.to(batch.source.device)

    def _labeller(self, head: nn.Module, fn):
        """``fn()`` under no gradient with the head, ``G_ts`` and ``C_s`` in eval mode (their modes restored)."""
        nets = [head, self.G_ts, self.C_s]
        modes = [n.training for n in nets]
        try:
            for n in nets:
                n.eval()
            with torch.no_grad():
                return fn()
        finally:
            for n, mode in zip(nets, modes):
                n.train(mode)

    def losses(self, head, batch):
        c = self.config
        xs, ys, xt = batch.source, batch.labels, batch.target
        n, m = xs.shape[0], xt.shape[0]
        rec = c.reconstruction_weight > 0
        z = self.noise(2 * n + m + (m if rec else 0), batch)
        z_st, z_ts, z_back = z[:n], z[n:n + m], z[n + m:2 * n + m]
        fake_t = self.G_st(xs, z_st)  # x̃_t = G_st(x_s)
        fake_s = self.G_ts(xt, z_ts)  # x̃_s = G_ts(x_t)
        # The head (C_t) on the target-like source images; the same term reaches G_st through the head.
        cls_t = self.spec.supervised(head(fake_t).float(), ys)
        cls_s = self.spec.supervised(self.C_s(xs).float(), ys)
        g_st = gan_loss(self.D_t(fake_t), True, c.gan_mode)
        g_ts = gan_loss(self.D_s(fake_s), True, c.gan_mode)
        back = self.G_ts(fake_t if c.consistency_both else fake_t.detach(), z_back)
        consistency = class_consistency_loss(self.C_s, back, ys, self.spec.supervised)
        translated_logits = self.C_s(fake_s)
        semantic = semantic_loss(translated_logits)
        loss_g = (c.gan_weight * (g_st + g_ts) + c.generator_class_weight * cls_t + c.consistency_weight * consistency
                  + c.semantic_weight * semantic)
        logs = {"supervised": float(cls_t.detach()), "source": float(cls_s.detach()),
                "g_gan_st": float(g_st.detach()), "g_gan_ts": float(g_ts.detach()),
                "consistency": float(consistency.detach()), "semantic": float(semantic.detach())}
        if rec:
            back_full = back if c.consistency_both else self.G_ts(fake_t, z_back)
            reconstruction = (F.mse_loss(back_full.float(), xs.float())
                              + F.mse_loss(self.G_st(fake_s, z[2 * n + m:]).float(), xt.float()))
            loss_g = loss_g + c.reconstruction_weight * reconstruction
            logs["reconstruction"] = float(reconstruction.detach())
        loss_head = cls_t
        loss_cs = cls_s + c.consistency_weight * consistency
        applied, share = False, 0.0
        if c.self_label != "none" and batch.step >= self.self_label_step(batch.steps):
            if c.self_label == "source":
                labeller = self._labeller(head, lambda: head(xt))
                term, share = self_label_loss(translated_logits, labeller, c.self_label_threshold)
                if term is not None:
                    loss_cs = loss_cs + c.self_label_weight * term
            else:
                labeller = self._labeller(head, lambda: self.C_s(self.G_ts(xt, z_ts)))
                term, share = self_label_loss(head(xt), labeller, c.self_label_threshold)
                if term is not None:
                    loss_head = loss_head + c.self_label_weight * term
            applied = term is not None
            if applied:
                logs["self_label"] = float(term.detach())
        logs.update({"self_label_applied": float(applied), "self_label_share": share})
        pooled_t = self.pool_t.query(fake_t.detach()).to(xt.dtype)
        pooled_s = self.pool_s.query(fake_s.detach()).to(xs.dtype)
        d_t = gan_loss(self.D_t(xt), True, c.gan_mode) + gan_loss(self.D_t(pooled_t), False, c.gan_mode)
        d_s = gan_loss(self.D_s(xs), True, c.gan_mode) + gan_loss(self.D_s(pooled_s), False, c.gan_mode)
        loss_d = d_t + d_s
        logs.update({"d_t": float(d_t.detach()), "d_s": float(d_s.detach()), "d": float(loss_d.detach())})
        return ({"head": loss_head, "source_classifier": loss_cs, "generators": loss_g, "discriminators": loss_d},
                logs)

    def predictor(self, head):
        return FusedPredictor(head, self.G_ts, self.C_s, self.config.fusion_weight)

    def source_predictor(self, head):
        # The same fusion from the source side: C_s reads the source image, the head its translation to the target,
        # w · softmax(C_s(x)) + (1 - w) · softmax(C_t(G_st(x, 0))). The target-side predictor would send a source
        # image through G_ts, a target-to-source translator, and say nothing about the source classes.
        return FusedPredictor(self.C_s, self.G_st, head, 1.0 - self.config.fusion_weight)

    @classmethod
    def conformance_example(cls, workdir=None):
        return {"ngf": 2, "n_blocks": 1, "noise_dim": 4, "noise_channels": 1, "ndf": 2, "n_layers_d": 1,
                "pool_size": 4, "self_label_threshold": 0.0}
