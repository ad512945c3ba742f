"""The recipe's schema: the typed sections a recipe is built into (data, train, the resolved plugins)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from ..config import bounded, show, to_dict
from ..data.transforms import size_hw
from ..errors import RecipeError


@dataclass
class DataConfig:
    """Where the domains come from and how training images are prepared.

    Two spellings name the domains. The two-domain one: ``source`` is domain A (labelled for the task) and
    ``target`` domain B, each a dataset (a mapping with ``name``). The general one: ``domains``, a mapping of
    domain names to datasets (or a list of sources, named ``A``, ``B``, ``C``, ...), for methods that take any
    number of domains; then ``source`` and ``target`` may name the domains the task uses as its source and target
    (default: the first two).

    Training images are resized to ``load_size``, randomly cropped to ``image_size`` and (if ``flip``) randomly
    flipped, as in CycleGAN's ``resize_and_crop`` preprocessing; ``augment`` (a list of registered transforms,
    ``[{name: flip}, {name: perspective}, ...]``) replaces the crop and flip with its own list, applied after the
    resize to ``load_size`` and identically to every domain (images not at ``image_size`` after it are resized to
    it). Evaluation images are resized to ``image_size`` unless the task asks for another size (the nets are fully
    convolutional). Sizes are one int (a square) or ``[height, width]``. Resizing is antialiased ``bilinear`` (the
    default) or ``bicubic`` (the official CycleGAN code's PIL resize).

    ``paired: true`` says that item i of the two domains' train splits shows the same scene (aligned pairs: KAIST's
    and MFNet's registered RGB-thermal frames, the synthetic route's ``paired`` thermal pass): every training step
    then takes the same index from both, with the same crop, flip and augmentation draws, as paired translators
    (Pix2pixHD) need. Unpaired sampling (the default) draws the two independently.
    """

    source: dict[str, Any] | str | None = None
    target: dict[str, Any] | str | None = None
    domains: dict[str, dict[str, Any]] | list[dict[str, Any]] | None = None
    augment: list[dict[str, Any]] | None = None
    image_size: int | list[int] = bounded(128, min=8)
    load_size: int | list[int] | None = None
    flip: bool = True
    channels: int = bounded(3, min=1, max=3)
    interpolation: Literal["bilinear", "bicubic"] = "bilinear"
    paired: bool = False

    def check(self) -> None:
        for name in ("image_size", "load_size"):
            value = getattr(self, name)
            if isinstance(value, list):
                if len(value) != 2 or not all(v >= 8 for v in value):
                    raise ValueError(f"{name} {show(value)} must be one int or [height, width], each at least 8")
                if value[0] == value[1]:
                    setattr(self, name, value[0])  # [s, s] is the square s: one spelling, one saved recipe
        if self.load_size is not None:
            (lh, lw), (h, w) = size_hw(self.load_size), size_hw(self.image_size)
            if lh < h or lw < w:
                raise ValueError(f"load_size {self.load_size} is smaller than image_size {self.image_size}")

    @property
    def hw(self) -> tuple[int, int]:
        """``image_size`` as (height, width)."""
        return size_hw(self.image_size)


@dataclass
class OptimGroup:
    """Adam settings of one group of nets; an unset field takes the ``train`` section's value."""

    lr: float | None = bounded(None, min=0.0, min_exclusive=True)
    beta1: float | None = bounded(None, min=0.0, max=1.0)
    beta2: float | None = bounded(None, min=0.0, max=1.0)
    weight_decay: float | None = bounded(None, min=0.0)


@dataclass
class TrainConfig:
    """The invariance learner's optimisation, after CycleGAN: Adam(2e-4, 0.5), constant then linear decay.

    ``generator`` and ``discriminator`` override the Adam settings (``lr``, ``beta1``, ``beta2``,
    ``weight_decay``) for the method's generator nets (generators, encoders, decoder, invariant model) and for its
    discriminators. ``critic_steps``: discriminator updates per generator update (the generator steps on every
    ``critic_steps``-th step; the discriminators on every step).
    """

    epochs: int = bounded(200, min=1, doc="total epochs (constant + decay)")
    decay_epochs: int = bounded(100, min=0, doc="the last epochs over which the learning rate decays linearly")
    steps_per_epoch: int | None = bounded(None, min=1, doc="steps in one epoch; default max(|A|, |B|) / batch")
    batch_size: int = bounded(1, min=1)
    lr: float = bounded(2e-4, min=0.0, min_exclusive=True)
    beta1: float = bounded(0.5, min=0.0, max=1.0)
    beta2: float = bounded(0.999, min=0.0, max=1.0)
    weight_decay: float = bounded(0.0, min=0.0)
    generator: OptimGroup = field(default_factory=OptimGroup)
    discriminator: OptimGroup = field(default_factory=OptimGroup)
    critic_steps: int = bounded(1, min=1)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Literal["fp32", "bf16", "fp16", "auto"] = "fp32"
    channels_last: bool | Literal["auto"] = field(default=False, metadata={"doc": (
        "train the nets channels-last (true) or contiguous (false); auto: time the run's generator update in both "
        "layouts before the first step and train in the faster (which one is faster depends on the processor: "
        "on a 2-core AVX2-only AMD EPYC the fp32 MDI step at 128 x 128 takes 5.4 s contiguous against 7.1 s "
        "channels-last; bf16 on AMX is faster channels-last); the choice is kept in the run's checkpoints")})
    convolution: Literal["direct", "winograd"] = field(default="direct", metadata={"doc": (
        "how the nets' 3 x 3 stride-1 convolutions compute on the CPU in fp32: direct (oneDNN) or winograd "
        "(Winograd's F(4 x 4, 3 x 3): a quarter of the multiplications, the tile transforms C loops compiled on "
        "first use; results within about 1e-5 of the direct ones; see docs/hardware.md). Elsewhere (a GPU, "
        "bf16 or fp16) they compute directly either way")})
    checkpoint_every: int = bounded(500, min=1)
    sample_every: int = bounded(500, min=0)
    log_every: int = bounded(25, min=1)
    num_workers: int = bounded(0, min=0)
    threads: int | None = bounded(None, min=1)
    flush_denormal: bool = field(default=False, metadata={"doc": (
        "on the CPU, compute subnormal floats (below 1.2e-38) as zero (torch.set_flush_denormal): weights that "
        "weight decay shrinks towards zero otherwise slow every step (FDN's colored digits after 2,500 steps: 97 "
        "pairs/s, 425 with this on, on a 2-core AMX CPU; benchmarks/denormal.py); false: IEEE subnormals, as the recipes' reported "
        "figures were measured unless they set it")})
    val_fraction: float = bounded(0.0, min=0.0, max=0.5, doc=(
        "the share of each domain's train split held out for the learner's validation criterion (the last images "
        "of the split; 0: none). The criterion is the weighted sum, over those images, of the generator terms of "
        "every loss that trains no discriminator and keeps no state (cycle, domain, SSIM discrepancy, triplet, "
        "identity, reconstruction: the adversarial terms are left out, as a GAN's own loss says little about "
        "convergence), lower is better; each validation writes a val record to metrics.jsonl"))
    validate_every: int = bounded(1, min=1, doc="epochs between validations (with val_fraction)")
    patience: int = bounded(0, min=0, doc=(
        "with val_fraction, stop once the criterion has not improved for this many validations (0: train every "
        "epoch); a stopped run is finished: --resume does not continue it"))
    report: bool = True
    loggers: list[Literal["jsonl", "tensorboard"]] = field(default_factory=lambda: ["jsonl"])

    def check(self) -> None:
        if self.decay_epochs > self.epochs:
            raise ValueError(f"decay_epochs {self.decay_epochs} is larger than epochs {self.epochs}")
        if self.patience and not self.val_fraction:
            raise ValueError(f"patience {self.patience} needs a held-out share of the train split; set val_fraction "
                             f"(now 0)")
        self._check_loggers()

    def _check_loggers(self) -> None:
        """``jsonl`` listed once (metrics.jsonl is always written: the report and ``--resume`` read it), no logger
        twice, and the package of each other logger importable (checked without importing it)."""
        import importlib.util

        key = "train.loggers"
        twice = sorted({name for name in self.loggers if self.loggers.count(name) > 1})
        if twice:
            raise RecipeError(f"{', '.join(twice)} listed more than once; name each logger once", key)
        if "jsonl" not in self.loggers:
            raise RecipeError(f"{show(self.loggers)} leaves out 'jsonl', which is always on (metrics.jsonl feeds the "
                              "report and --resume); list it with the others, e.g. [jsonl, tensorboard]", key)
        if "tensorboard" in self.loggers and importlib.util.find_spec("tensorboard") is None:
            raise RecipeError("the tensorboard logger needs the tensorboard package, which is not installed; "
                              "pip install tensorboard (or pip install 'domadapt[tensorboard]'), or remove it", key)

    def adam(self, group: str) -> dict[str, Any]:
        """``lr``, ``betas`` and ``weight_decay`` of ``group`` (``generator`` or ``discriminator``)."""
        g: OptimGroup = getattr(self, group)
        pick = lambda name: getattr(self, name) if getattr(g, name) is None else getattr(g, name)  # noqa: E731
        return {"lr": pick("lr"), "betas": (pick("beta1"), pick("beta2")), "weight_decay": pick("weight_decay")}


@dataclass
class PluginSpec:
    """A resolved plugin: its registered name, the class the registry gave, and its built ``Config``."""

    name: str
    cls: Any = field(repr=False)
    config: Any

    def build(self, **kwargs: Any) -> Any:
        """A new instance of the plugin with the recipe's options (``kwargs``: what its group's constructor takes
        besides the config, such as a method's ``channels``)."""
        return self.cls(self.config, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **(to_dict(self.config) or {})}


@dataclass
class LossSpec(PluginSpec):
    """A resolved constraint loss with its weight in the objective; ``use`` is the registered loss it is an
    instance of (its own ``name`` unless the recipe says ``use:``, so one loss class can appear under several
    names)."""

    weight: float = 1.0
    use: str = ""

    def __post_init__(self):
        self.use = self.use or self.name

    def to_dict(self) -> dict[str, Any]:
        head = {"weight": self.weight} if self.use == self.name else {"use": self.use, "weight": self.weight}
        return {**head, **(to_dict(self.config) or {})}


@dataclass
class DomainSpec(PluginSpec):
    """A resolved domain: its ``domain`` name in the recipe and its dataset (``name``, ``cls``, ``config``)."""

    domain: str = ""


@dataclass
class Recipe:
    """A validated recipe. Build one with :func:`load_recipe` or :func:`parse_recipe`."""

    name: str
    seed: int
    data: DataConfig
    domains: list[DomainSpec]
    method: PluginSpec
    losses: list[LossSpec]
    train: TrainConfig
    task: PluginSpec | None
    origin: str = ""
    augment: list[PluginSpec] = field(default_factory=list)
    source_domain: str = "A"
    target_domain: str = "B"

    def domain(self, name: str) -> DomainSpec:
        """The domain called ``name``."""
        for spec in self.domains:
            if spec.domain == name:
                return spec
        raise KeyError(f"unknown domain {name!r}; the recipe's domains: {', '.join(self.domain_names)}")

    @property
    def domain_names(self) -> tuple[str, ...]:
        return tuple(spec.domain for spec in self.domains)

    @property
    def source(self) -> DomainSpec:
        """The task's source domain (domain A of the two-domain spelling)."""
        return self.domain(self.source_domain)

    @property
    def target(self) -> DomainSpec:
        """The task's target domain (domain B of the two-domain spelling)."""
        return self.domain(self.target_domain)

    def to_dict(self) -> dict[str, Any]:
        data = to_dict(self.data)
        if self.data.domains is None:
            # The two-domain spelling stays as it was written (and as runs saved before ``domains`` existed).
            data["source"] = self.source.to_dict()
            data["target"] = self.target.to_dict()
            del data["domains"]
        else:
            data["domains"] = {spec.domain: spec.to_dict() for spec in self.domains}
            data["source"], data["target"] = self.source_domain, self.target_domain
        if data.get("augment") is None:
            del data["augment"]
        else:
            data["augment"] = [spec.to_dict() for spec in self.augment]
        return {
            "name": self.name,
            "seed": self.seed,
            "data": data,
            "method": self.method.to_dict(),
            "losses": {spec.name: spec.to_dict() for spec in self.losses},
            "train": to_dict(self.train),
            "task": self.task.to_dict() if self.task else None,
        }


@dataclass
class _RecipeFile:
    name: str = "recipe"
    seed: int = bounded(0, min=0, max=2**32 - 1)
    data: dict[str, Any] = field(default_factory=dict)
    method: dict[str, Any] = field(default_factory=lambda: {"name": "mdi"})
    losses: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    task: dict[str, Any] | None = None
