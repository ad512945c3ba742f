"""CycleGAN generator and discriminator architectures.

The networks follow the official CycleGAN release layer for layer, so that parameter counts and weight shapes
match it:

    Jun-Yan Zhu, Taesung Park, Phillip Isola, Alexei A. Efros. "Unpaired Image-to-Image Translation using
    Cycle-Consistent Adversarial Networks." ICCV 2017. arXiv:1703.10593.

The generator is the residual network of Johnson et al. ("Perceptual Losses for Real-Time Style Transfer and
Super-Resolution", ECCV 2016) and the discriminator is the 70x70 PatchGAN of Isola et al. ("Image-to-Image
Translation with Conditional Adversarial Networks", CVPR 2017).

Norms and padding are chosen by name (``"instance"``, ``"batch"``, ``"none"``; ``"reflect"``, ``"replicate"``,
``"zero"``) so that recipes can set them from plain configuration values.
"""

from __future__ import annotations

import functools
import inspect
import typing
from typing import Callable, Literal, Union

import torch
import torch.utils.checkpoint
from torch import nn

from domadapt.nets.residual import lean_form, lean_residual
from domadapt.nets.winograd import WinogradConv2d

NORM_KINDS = ("instance", "batch", "none")
PADDING_TYPES = ("reflect", "replicate", "zero")
INIT_TYPES = ("normal", "xavier", "kaiming", "orthogonal")


def get_norm_layer(kind: str) -> Callable[[int], nn.Module]:
    """Return a factory that builds a normalisation layer for a given channel count.

    Args:
        kind: ``"instance"`` (InstanceNorm2d without affine parameters or running statistics), ``"batch"``
            (BatchNorm2d with affine parameters and running statistics) or ``"none"`` (identity).

    Returns:
        A callable taking the number of channels and returning an ``nn.Module``.

    Raises:
        ValueError: if ``kind`` is not one of the accepted names.
    """
    if kind == "instance":
        return functools.partial(InstanceNorm2d, affine=False, track_running_stats=False)
    if kind == "batch":
        return functools.partial(nn.BatchNorm2d, affine=True, track_running_stats=True)
    if kind == "none":
        return lambda num_features: nn.Identity()
    raise ValueError(f"unknown norm {kind!r}; expected one of {', '.join(NORM_KINDS)}")


class InstanceNorm2d(nn.InstanceNorm2d):
    """``nn.InstanceNorm2d`` that keeps a channels-last input channels-last, and avoids a PyTorch gradient bug.

    PyTorch computes instance norm as batch norm over a ``(1, N * C, H, W)`` view, which needs a channels-first
    tensor: a channels-last input is copied to channels-first, the output comes back channels-first, and the next
    channels-last convolution copies it again. For one sample, instance norm *is* training-mode batch norm without
    running statistics, and batch norm has channels-last kernels; so a channels-last batch is normalised one sample
    at a time that way. Statistics and formula are the same (biased variance, ``eps`` inside the square root). Its
    backward kernel is fast only when the incoming gradient is channels-last too, and gradients that losses send
    back arrive channels-first (and travel down the residual stream unchanged), so a hook makes the gradient
    channels-last first. Measured on this library's invariant model (9 blocks, 64 channels, 128x128, bf16
    channels-last, forward and backward on a 2-core AMX CPU): 162 ms against 230 ms at batch 1, 291 against 458 ms
    at batch 2 (``benchmarks/train_step.py`` measures the whole training step).

    Other inputs (channels-first, affine or tracked statistics, one channel, one pixel, empty, not 4-D) take the
    stock path, with one guard: PyTorch's own instance norm (2.14 on CPU) returns a wrong input gradient for a
    batch of one sample whenever the gradient that reaches it is channels-last (``torch.autograd.gradcheck``
    fails; more than one sample, or one channel, is unaffected). That happens in a channels-last generator at
    batch 1, the CycleGAN setting. On that path a hook hands the kernel a channels-first gradient.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] == 1:  # with one channel both layouts are the same memory
            return super().forward(x)
        if (self.affine or self.track_running_stats or x.shape[0] == 0 or x.shape[2] * x.shape[3] == 1
                or not x.is_contiguous(memory_format=torch.channels_last)):
            y = super().forward(x)
            if y.requires_grad and x.shape[0] == 1:
                y.register_hook(_channels_first_grad)
            return y
        if x.shape[0] == 1:
            y = nn.functional.batch_norm(x, None, None, training=True, eps=self.eps)
        else:
            y = torch.cat([nn.functional.batch_norm(s, None, None, training=True, eps=self.eps)
                           for s in x.split(1)])
        return keep_grad_channels_last(y)


def keep_grad_channels_last(t: torch.Tensor) -> torch.Tensor:
    """Make the gradient that reaches ``t`` in the backward pass channels-last, where ``t`` is a channels-last map.

    Ops such as slicing, ``split`` and reshaping send gradients back channels-first whatever the layout of the
    forward tensor; a channels-last net that receives one pays for it in every later kernel (a mixed-layout add of
    a (2, 64, 128, 128) bf16 gradient takes 3.1 ms against 0.4 ms on a 2-core CPU; batch norm's backward is ~9x
    slower). Returns ``t`` itself (the hook is registered on it); a no-op for other tensors.
    """
    if (t.requires_grad and t.dim() == 4 and t.shape[1] > 1
            and t.is_contiguous(memory_format=torch.channels_last)):
        t.register_hook(_channels_last_grad)
    return t


def _channels_last_grad(grad: torch.Tensor | None) -> torch.Tensor | None:
    return None if grad is None else grad.contiguous(memory_format=torch.channels_last)


def _channels_first_grad(grad: torch.Tensor | None) -> torch.Tensor | None:
    return None if grad is None else grad.contiguous()


def norm_uses_bias(kind: str) -> bool:
    """Whether convolutions followed by a norm of this kind should carry a bias.

    The official code sets ``use_bias = norm_layer == InstanceNorm2d``: batch norm's own shift makes a conv bias
    redundant, while affine-free instance norm does not have one. Without any norm the bias is the only shift left,
    so it is kept.

    Raises:
        ValueError: if ``kind`` is not a norm name accepted by :func:`get_norm_layer`.
    """
    if kind not in NORM_KINDS:
        raise ValueError(f"unknown norm {kind!r}; expected one of {', '.join(NORM_KINDS)}")
    return kind != "batch"


def _check_positive(name: str, value: int, minimum: int = 1) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


class ResnetBlock(nn.Module):
    """A residual block of two 3x3 convolutions: ``x + conv_block(x)``.

    Args:
        dim: number of input and output channels.
        padding_type: ``"reflect"``, ``"replicate"`` or ``"zero"``.
        norm: a norm name accepted by :func:`get_norm_layer`.
        use_dropout: insert ``Dropout(0.5)`` between the two convolutions.
        use_bias: give the convolutions a bias; ``None`` applies the official rule (:func:`norm_uses_bias`).

    Raises:
        ValueError: on an unknown norm or padding type, or a non-positive ``dim``.
    """

    def __init__(
        self, dim: int, padding_type: str = "reflect", norm: str = "instance", use_dropout: bool = False,
        use_bias: bool | None = None,
    ):
        super().__init__()
        _check_positive("dim", dim)
        norm_layer = get_norm_layer(norm)
        if use_bias is None:
            use_bias = norm_uses_bias(norm)
        self.conv_block = self.build_conv_block(dim, padding_type, norm_layer, use_dropout, use_bias)
        # Recompute this block in the backward pass instead of keeping its activations (see set_checkpointing).
        self.checkpoint = False

    @staticmethod
    def build_conv_block(
        dim: int, padding_type: str, norm_layer: Callable[[int], nn.Module], use_dropout: bool, use_bias: bool
    ) -> nn.Sequential:
        """Build pad-conv-norm-ReLU-[dropout]-pad-conv-norm as an ``nn.Sequential``."""
        layers: list[nn.Module] = []
        for second in (False, True):
            pad, conv_padding = _padding(padding_type)
            if pad is not None:
                layers.append(pad)
            layers += [nn.Conv2d(dim, dim, kernel_size=3, padding=conv_padding, bias=use_bias), norm_layer(dim)]
            if not second:
                layers.append(nn.ReLU(True))
                if use_dropout:
                    layers.append(nn.Dropout(0.5))
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return ``x + conv_block(x)``."""
        level = self.checkpoint
        if level == "norms":
            form = lean_form(self.conv_block)
            if form is not None:
                return lean_residual(form, x) if torch.is_grad_enabled() else x + self.conv_block(x)
            # another form (batch norm, say): no convolution twice where convs can keep them (direct ones)
            level = "blocks" if any(isinstance(m, WinogradConv2d) for m in self.conv_block) else "convs"
        return x + checkpointed(self.conv_block, level, x)


# The recipe type of a method's ``checkpoint`` option; ``true`` / ``false`` (the older form) mean blocks / none.
CheckpointLevel = Union[Literal["none", "norms", "convs", "blocks", "nets"], bool]
CHECKPOINT_LEVELS = typing.get_args(typing.get_args(CheckpointLevel)[0])


_CONVOLUTIONS = {torch.ops.aten.convolution.default}


def _keep_convolutions(ctx, op, *args, **kwargs):
    """The policy of ``"convs"`` checkpointing: keep what convolutions compute, recompute every other op."""
    policy = torch.utils.checkpoint.CheckpointPolicy
    return policy.MUST_SAVE if op in _CONVOLUTIONS else policy.PREFER_RECOMPUTE


def _without_autocast_cache(fn: Callable[..., torch.Tensor]) -> Callable[..., torch.Tensor]:
    """``fn`` with autocast's weight-cast cache off inside it, where autocast is on for its input's device.

    Selective checkpointing replays in the backward pass exactly the ops its forward pass saw. Under autocast a
    weight is cast once per autocast region and then taken from a cache, so a block called a second time in one
    forward pass (a generator applied to its own output for the cycle) casts nothing, while its recompute in the
    backward pass, outside that region, casts again: an op the replay has no record of. With the cache off the
    block casts its weights on every call, in the forward pass and in the recompute alike (the same values)."""
    def run(*args: torch.Tensor) -> torch.Tensor:
        device = args[0].device.type
        if not torch.is_autocast_enabled(device):
            return fn(*args)
        with torch.autocast(device, dtype=torch.get_autocast_dtype(device), cache_enabled=False):
            return fn(*args)
    return run


@functools.lru_cache(maxsize=8)
def _takes_keyword(fn: Callable, name: str) -> bool:
    """Whether ``fn`` (this PyTorch's ``torch.utils.checkpoint.checkpoint``) has the keyword argument ``name``:
    anything it does not name goes on to the checkpointed function, which would fail on it. Read once per
    function, not on every block's call."""
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def checkpointed(fn: Callable[..., torch.Tensor], enabled: bool | str, *args: torch.Tensor):
    """Run ``fn(*args)``; when ``enabled`` and autograd is recording, keep only the inputs and recompute the rest
    in the backward pass (non-reentrant activation checkpointing: nests, and replays autocast and RNG state).
    ``enabled="convs"`` keeps the convolutions' outputs too and recomputes only the other ops (selective
    checkpointing: pads, norms, ReLUs)."""
    if enabled and torch.is_grad_enabled():
        if enabled == "convs":
            context = functools.partial(torch.utils.checkpoint.create_selective_checkpoint_contexts,
                                        _keep_convolutions)
            # respect_saved_tensors_hooks (PyTorch 2.14 on): what it keeps goes through saved-tensor hooks like any
            # saved tensor, so the trainer's memory estimate counts it; older versions have no such argument (and
            # hand what they do not name to the function)
            takes = _takes_keyword(torch.utils.checkpoint.checkpoint, "respect_saved_tensors_hooks")
            extra = {"respect_saved_tensors_hooks": True} if takes else {}
            return torch.utils.checkpoint.checkpoint(_without_autocast_cache(fn), *args, use_reentrant=False,
                                                     context_fn=context, **extra)
        return torch.utils.checkpoint.checkpoint(fn, *args, use_reentrant=False)
    return fn(*args)


def set_checkpointing(net: nn.Module, level: str | bool = "blocks") -> int:
    """Choose what ``net`` recomputes in the backward pass instead of storing (activation checkpointing).

    Levels: ``"none"``; ``"norms"``, each :class:`ResnetBlock` keeps its input and its first norm's output and
    recomputes its pads and ReLUs (no convolution runs twice; :mod:`domadapt.nets.residual`; blocks of another
    form than pad-conv-instance norm-ReLU-pad-conv-instance norm keep ``"convs"``, or ``"blocks"`` where their
    convolutions are Winograd's); ``"convs"``, each :class:`ResnetBlock` keeps its input and its two
    convolutions' outputs and recomputes its pads, norms and ReLUs (no convolution runs twice; about 40 % less of
    the blocks' activation memory); ``"blocks"``, each :class:`ResnetBlock` keeps only its input (one more
    forward pass of the blocks); ``"nets"``, as ``"blocks"`` and in addition each call of a generator or invariant
    model keeps only its input, so a net's stems and up-sampling layers are recomputed too and at most one net's
    block inputs are held at a time during the backward pass (a second extra forward pass of the blocks).
    ``True`` and ``False`` mean ``"blocks"`` and ``"none"``. The numbers computed are the same at every level
    (at ``"norms"`` but for rounding).

    Returns:
        How many residual blocks recompute.

    Raises:
        ValueError: on an unknown level.
    """
    if isinstance(level, bool):
        level = "blocks" if level else "none"
    if level not in CHECKPOINT_LEVELS:
        raise ValueError(f"unknown checkpoint level {level!r}; expected one of {', '.join(CHECKPOINT_LEVELS)}")
    blocks = 0
    for module in net.modules():
        if isinstance(module, ResnetBlock):
            module.checkpoint = level if level in ("norms", "convs") else level != "none"
            blocks += 1
        elif hasattr(module, "checkpoint_net"):
            module.checkpoint_net = level == "nets"
    return blocks if level != "none" else 0


class ReflectionPad2d(nn.ReflectionPad2d):
    """``nn.ReflectionPad2d`` that keeps its input's dtype under autocast.

    CPU autocast runs reflection padding in fp32, so in a bf16 net every pad would cast up and the next conv cast
    back down. Padding only moves values, so doing it in bf16 changes no number and saves both copies.
    """

    def forward(self, x):
        kind = x.device.type
        if torch.amp.is_autocast_available(kind) and torch.is_autocast_enabled(kind):
            with torch.autocast(kind, enabled=False):
                return super().forward(x)
        return super().forward(x)


def _padding(padding_type: str) -> tuple[nn.Module | None, int]:
    """Return the explicit padding layer (if any) and the conv's own padding for a 3x3 convolution."""
    if padding_type == "reflect":
        return ReflectionPad2d(1), 0
    if padding_type == "replicate":
        return nn.ReplicationPad2d(1), 0
    if padding_type == "zero":
        return None, 1
    raise ValueError(f"unknown padding_type {padding_type!r}; expected one of {', '.join(PADDING_TYPES)}")


class ResnetGenerator(nn.Module):
    """The CycleGAN ResNet generator: c7s1-ngf, two stride-2 downsamplings, residual blocks, two upsamplings.

    Heights and widths divisible by 4 come back at the input size. The output passes through ``tanh``, so it lies
    in ``[-1, 1]``, matching images normalised to that range.

    Args:
        input_nc: channels of the input image.
        output_nc: channels of the output image.
        ngf: filters of the first convolution; the bottleneck has ``4 * ngf``.
        norm: a norm name accepted by :func:`get_norm_layer`.
        use_dropout: use dropout inside the residual blocks.
        n_blocks: number of residual blocks (9 for 256x256 images in the paper, 6 for 128x128).
        padding_type: padding inside the residual blocks: ``"reflect"``, ``"replicate"`` or ``"zero"``.

    Raises:
        ValueError: on an unknown norm or padding type, or a bad channel or block count.
    """

    def __init__(
        self, input_nc: int, output_nc: int, ngf: int = 64, norm: str = "instance", use_dropout: bool = False,
        n_blocks: int = 9, padding_type: str = "reflect",
    ):
        super().__init__()
        for name, value in (("input_nc", input_nc), ("output_nc", output_nc), ("ngf", ngf)):
            _check_positive(name, value)
        _check_positive("n_blocks", n_blocks, minimum=0)
        norm_layer = get_norm_layer(norm)
        use_bias = norm_uses_bias(norm)
        _padding(padding_type)  # fail early even when n_blocks == 0

        layers: list[nn.Module] = [ReflectionPad2d(3), nn.Conv2d(input_nc, ngf, 7, padding=0, bias=use_bias)]
        layers += [norm_layer(ngf), nn.ReLU(True)]
        for mult in (1, 2):  # two stride-2 downsamplings: ngf -> 2 ngf -> 4 ngf
            layers += [nn.Conv2d(ngf * mult, ngf * mult * 2, 3, stride=2, padding=1, bias=use_bias)]
            layers += [norm_layer(ngf * mult * 2), nn.ReLU(True)]
        layers += [ResnetBlock(ngf * 4, padding_type, norm, use_dropout, use_bias) for _ in range(n_blocks)]
        for mult in (4, 2):  # output_padding=1 makes each upsampling exactly undo a downsampling
            out = ngf * mult // 2
            layers += [nn.ConvTranspose2d(ngf * mult, out, 3, stride=2, padding=1, output_padding=1, bias=use_bias)]
            layers += [norm_layer(out), nn.ReLU(True)]
        layers += [ReflectionPad2d(3), nn.Conv2d(ngf, output_nc, kernel_size=7, padding=0), nn.Tanh()]
        self.model = nn.Sequential(*layers)
        self.checkpoint_net = False  # recompute the whole call in the backward pass (see set_checkpointing)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Translate a batch ``(N, input_nc, H, W)`` into ``(N, output_nc, H, W)`` in ``[-1, 1]``."""
        return checkpointed(self.model, self.checkpoint_net, x)


class NLayerDiscriminator(nn.Module):
    """The PatchGAN discriminator; with ``n_layers=3`` each output logit sees a 70x70 input patch.

    The output is a map of raw logits (no sigmoid), so the loss decides between BCE-with-logits and least squares.

    Args:
        input_nc: channels of the input image.
        ndf: filters of the first convolution; later ones double up to ``8 * ndf``.
        n_layers: number of stride-2 convolutions.
        norm: a norm name accepted by :func:`get_norm_layer`.

    Raises:
        ValueError: on an unknown norm, or a bad channel or layer count.
    """

    def __init__(self, input_nc: int, ndf: int = 64, n_layers: int = 3, norm: str = "instance"):
        super().__init__()
        _check_positive("input_nc", input_nc)
        _check_positive("ndf", ndf)
        _check_positive("n_layers", n_layers, minimum=0)
        norm_layer = get_norm_layer(norm)
        use_bias = norm_uses_bias(norm)
        kw, padw = 4, 1

        # The first layer has no norm, so it keeps its bias whatever the norm kind.
        layers: list[nn.Module] = [nn.Conv2d(input_nc, ndf, kw, stride=2, padding=padw), nn.LeakyReLU(0.2, True)]
        nf_mult = 1
        for n in range(1, n_layers):
            nf_mult_prev, nf_mult = nf_mult, min(2**n, 8)
            layers += [nn.Conv2d(ndf * nf_mult_prev, ndf * nf_mult, kw, stride=2, padding=padw, bias=use_bias)]
            layers += [norm_layer(ndf * nf_mult), nn.LeakyReLU(0.2, True)]
        nf_mult_prev, nf_mult = nf_mult, min(2**n_layers, 8)
        # The last two convs have stride 1, widening the receptive field to 70x70 without shrinking the map more.
        layers += [nn.Conv2d(ndf * nf_mult_prev, ndf * nf_mult, kw, stride=1, padding=padw, bias=use_bias)]
        layers += [norm_layer(ndf * nf_mult), nn.LeakyReLU(0.2, True)]
        layers += [nn.Conv2d(ndf * nf_mult, 1, kw, stride=1, padding=padw)]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Return the patch logit map ``(N, 1, H', W')`` for a batch ``(N, input_nc, H, W)``."""
        return self.model(x)


def init_weights(net: nn.Module, init_type: str = "normal", gain: float = 0.02) -> nn.Module:
    """Initialise a network in place the way the official CycleGAN code does.

    Convolution (including transposed) and linear weights are drawn by ``init_type`` and their biases set to 0;
    BatchNorm2d weights are drawn from N(1, gain) and their biases set to 0. Other modules keep their defaults.

    Args:
        net: the network to initialise.
        init_type: ``"normal"`` (N(0, gain)), ``"xavier"`` (Xavier normal with ``gain``), ``"kaiming"`` (Kaiming
            normal, fan-in, ``a=0``; ``gain`` is unused) or ``"orthogonal"`` (with ``gain``).
        gain: standard deviation for ``"normal"``, scaling factor for ``"xavier"`` and ``"orthogonal"``.

    Returns:
        ``net``, for chaining.

    Raises:
        ValueError: if ``init_type`` is unknown.
    """
    if init_type not in INIT_TYPES:
        raise ValueError(f"unknown init_type {init_type!r}; expected one of {', '.join(INIT_TYPES)}")

    def init_module(m: nn.Module) -> None:
        if isinstance(m, (nn.modules.conv._ConvNd, nn.Linear)):
            if init_type == "normal":
                nn.init.normal_(m.weight, 0.0, gain)
            elif init_type == "xavier":
                nn.init.xavier_normal_(m.weight, gain=gain)
            elif init_type == "kaiming":
                nn.init.kaiming_normal_(m.weight, a=0, mode="fan_in")
            else:
                nn.init.orthogonal_(m.weight, gain=gain)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d) and m.affine:
            # BatchNorm's weight is a scale, not a filter, so it is centred on 1 rather than 0.
            nn.init.normal_(m.weight, 1.0, gain)
            nn.init.zeros_(m.bias)

    net.apply(init_module)
    return net
