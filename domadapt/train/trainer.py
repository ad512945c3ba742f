"""The trainer: fits a method's nets on unpaired images of two domains.

The loop is CycleGAN's: per step, one generator update on the weighted sum of the recipe's constraint losses
(discriminators frozen), then one discriminator update on their adversarial terms with fakes from the image pool;
Adam(lr, beta1 0.5); the learning rate is constant for ``epochs - decay_epochs`` epochs, then decays linearly
(the official ``linear`` policy). Each group of nets (generator side, discriminators) may have its own Adam settings
(``train.generator`` / ``train.discriminator``), and ``train.critic_steps`` gives the discriminators that many
updates per generator update. A loss's own trainable parameters are optimised with the generator side; its frozen
nets and buffers live on the run's device. The trainer owns devices, precision, data-parallel processes, checkpoints,
logging and the progress display; the method and its losses own the maths.

Data parallel: under ``torchrun`` (``WORLD_SIZE > 1``) each process trains on its own share of every epoch's pairs,
the generator and discriminator steps are wrapped in ``DistributedDataParallel`` (gloo on CPU, NCCL on CUDA) and
only rank 0 writes files. A checkpoint holds every process's own state (its RNG states, its losses' image pools and
its nets' buffers, such as unsynchronised batch-norm statistics), so a resumed run continues each process exactly.

Stopping: SIGINT (Ctrl-C) or SIGTERM ends the step under way, writes a checkpoint and raises
:class:`~domadapt.errors.Interrupted`; a second signal stops at once. ``--resume`` continues from that checkpoint,
or from the previous one (``previous.pt``) when ``last.pt`` cannot be read.
"""

from __future__ import annotations

import math
import os
import random
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Subset

from ..data.transforms import size_hw
from ..data.unaligned import UnalignedPairs
from ..errors import CheckpointError, DataError, Interrupted, TrainingError
from ..recipe import Recipe, dump_recipe
from ..optim import FUSED_ADAM_DEVICES, make_adam
from ..rundir import RunDir
from .callbacks import Callback
from .checkpoint import load_checkpoint, previous_path, rng_state, save_checkpoint, set_rng_state
from .loggers import RunLoggers
from .precision import Precision, describe_device, resolve_device, resolve_precision, skip_unusable_triton
from .progress import TrainProgress
from .visuals import save_grid

__all__ = ["Trainer", "build_method", "GeneratorStep", "DiscriminatorStep"]


def build_method(recipe: Recipe) -> nn.Module:
    """The recipe's method with freshly initialised nets (seeded by the recipe's seed), told the recipe's domain
    names."""
    torch.manual_seed(recipe.seed)
    extra = {}
    if recipe.method.cls.takes_image_size:
        extra["image_size"] = size_hw(recipe.data.image_size)  # nets whose shapes depend on it (FDN's linear toy)
    method = recipe.method.build(channels=recipe.data.channels, **extra)
    method.set_domains(recipe.domain_names)
    return method


def build_losses(recipe: Recipe, device: torch.device | str) -> list[tuple[str, float, nn.Module]]:
    """``(name, weight, loss)`` for every loss of the recipe, on ``device`` (a loss may hold buffers or a frozen
    network: a perceptual loss's backbone)."""
    return [(spec.name, spec.weight, spec.build().to(device)) for spec in recipe.losses]


def trainable_loss_parameters(loss: nn.Module) -> dict[str, nn.Parameter]:
    """A loss's parameters that are trained (with the generator side); frozen nets are not."""
    return {n: p for n, p in loss.named_parameters() if p.requires_grad}


def place_method(method: nn.Module, recipe: Recipe, device: torch.device | str) -> nn.Module:
    """``method`` on ``device``, in the memory format the recipe trains in (``train.channels_last``)."""
    method = method.to(device)
    if recipe.train.channels_last:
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


def _set_requires_grad(nets: nn.Module, flag: bool) -> None:
    for p in nets.parameters():
        p.requires_grad_(flag)


class _StopRequest:
    """The first SIGINT / SIGTERM asks the loop to stop after the current step (with a checkpoint); a second one
    interrupts at once."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handle(self, signum, frame):
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                num = getattr(signal, name, None)
                if num is not None:
                    self._old[num] = signal.signal(num, self._handle)
        return self

    def __exit__(self, *exc):
        for num, old in self._old.items():
            signal.signal(num, old)
        self._old = {}


class Trainer:
    """Fits ``recipe``'s method, writing checkpoints, metrics and image grids under ``run_dir``.

    Args:
        recipe: a validated recipe.
        run_dir: the run directory (created by the caller; the CLI refuses to reuse one silently).
        resume: continue from ``run_dir/checkpoints/last.pt``.
        show_progress: draw a rich progress bar (rank 0 only).
        stop_at_step: stop after this global step as an interruption would (no final checkpoint beyond the
            regular ones); for time-boxed runs and for testing resumption.
        log: called with one-line notes (a changed schedule on resume, a fallback to the previous checkpoint);
            default: printed.
        callbacks: :class:`~domadapt.train.callbacks.Callback` objects called at fixed points of the fit (the API
            attaches the live report here), on the writing process only.
    """

    def __init__(self, recipe: Recipe, run_dir: str | Path, resume: bool = False, show_progress: bool = True,
                 console: Any = None, stop_at_step: int | None = None, log: Any = None,
                 callbacks: list[Callback] | tuple[Callback, ...] = ()):
        self.stop_at_step = stop_at_step
        self.log = log or print
        self.callbacks = list(callbacks)
        self.recipe = recipe
        self.run = RunDir(run_dir)
        self.run_dir = self.run.path
        self.resume = resume
        self.show_progress = show_progress
        self.console = console
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self._owns_process_group = False  # set when this trainer starts the process group (and so closes it)
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        cfg = recipe.train
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        # Process-wide, like the thread count; False where the CPU cannot (said in the fast-path line).
        self.flushing_denormals = bool(cfg.flush_denormal and torch.set_flush_denormal(True))
        self.device = resolve_device(cfg.device, self.local_rank)
        skip_unusable_triton()  # where no GPU is visible; before torch.optim's first step imports torch._dynamo
        self.precision: Precision = resolve_precision(cfg.precision, self.device)
        self.checkpoint_path = self.run.last_checkpoint

    def fast_paths(self) -> str:
        """One line saying which precision and which fast paths this run takes, and why (``fit`` logs it)."""
        cfg, p = self.recipe.train, self.precision
        parts = [p.describe(),
                 f"channels_last {'on' if cfg.channels_last else 'off'} (train.channels_last)",
                 "fused Adam" if self.device.type in FUSED_ADAM_DEVICES else "Adam (no fused kernel on this device)"]
        if cfg.flush_denormal:
            parts.append("subnormals flushed to zero" if self.flushing_denormals else
                         "train.flush_denormal asked for, but this CPU cannot flush subnormals (needs x86 SSE3)")
        return f"{describe_device(self.device)}: " + "; ".join(parts)

    # ----------------------------------------------------------------------------------------------- set-up
    def _init_distributed(self) -> None:
        if self.world > 1 and not dist.is_initialized():
            backend = "nccl" if self.device.type == "cuda" else "gloo"
            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
            dist.init_process_group(backend=backend)
            self._owns_process_group = True

    def _data(self) -> UnalignedPairs:
        r = self.recipe
        domains = [spec.build().load("train") for spec in r.domains]
        cfg = r.train
        per_step = cfg.batch_size * self.world
        length = cfg.steps_per_epoch * per_step if cfg.steps_per_epoch else None
        transforms = [spec.build() for spec in r.augment]
        self.held_out = None
        if cfg.val_fraction:
            domains, held = self._hold_out(domains)
            # Validation pairs: the held-out images at the recipe's size, centre crops of the same resize (the
            # crop is drawn from the pairs' own generator, fixed by the seed), no flips and no augmentations.
            self.held_out = UnalignedPairs(held[0], held[1], r.data.image_size, r.data.load_size, False,
                                           r.data.channels, r.seed, None, r.data.interpolation, more=held[2:],
                                           step_size=cfg.batch_size)
            self.held_out.set_epoch(0)
        pairs = UnalignedPairs(domains[0], domains[1], r.data.image_size, r.data.load_size, r.data.flip,
                               r.data.channels, r.seed, length, r.data.interpolation, more=domains[2:],
                               step_size=per_step, transforms=transforms)
        # Whole steps only: every process takes the same number of batches.
        self.steps_per_epoch = max(1, len(pairs) // per_step)
        return pairs

    def _hold_out(self, domains: list) -> tuple[list, list]:
        """Each domain's train split cut in two: its first images train, its last ``train.val_fraction`` validate."""
        cfg, names = self.recipe.train, self.recipe.domain_names
        train, held = [], []
        for name, d in zip(names, domains):
            n = len(d)
            k = max(1, round(cfg.val_fraction * n))
            if n - k < 1:
                raise DataError(f"domain {name!r} has {n} train image(s): holding out {k} for validation "
                                f"(train.val_fraction {cfg.val_fraction}) leaves none to train on")
            train.append(Subset(d, range(n - k)))
            held.append(Subset(d, range(n - k, n)))
        return train, held

    @torch.no_grad()
    def _validate(self, method: nn.Module, losses) -> dict[str, float]:
        """The held-out criterion and its terms (each averaged over the held-out pairs), the method left as it
        was; the random state of the run is not touched (a validation draws nothing from it)."""
        names = self.recipe.domain_names
        scored = [(n, w, l) for n, w, l in losses if not l.uses_discriminators and not l.extra_state_dict()]
        saved = rng_state()
        was_training = method.training
        method.eval()
        sums: dict[str, float] = {}
        total, count = 0.0, 0
        try:
            loader = DataLoader(self.held_out, batch_size=self.recipe.train.batch_size, shuffle=False)
            for x_a, x_b, pair in loader:
                x_a, x_b = self._to_device(x_a), self._to_device(x_b)
                domains = (names[int(pair[0, 0])], names[int(pair[0, 1])])
                ctx = method.context(x_a, x_b, domains)
                n = x_a.shape[0]
                with self.precision.autocast():
                    for name, weight, loss in scored:
                        for direction, value in loss(ctx).items():
                            v = float(value.float())
                            sums[f"val_{name}_{direction}"] = sums.get(f"val_{name}_{direction}", 0.0) + v * n
                            total += weight * v * n
                count += n
                del ctx
        finally:
            method.train(was_training)
            set_rng_state(saved)
        return {"val_criterion": total / max(count, 1), **{k: v / max(count, 1) for k, v in sums.items()}}

    def _after_validation(self, epoch: int, step: int, record: dict[str, float]) -> bool:
        """Keep the curve and the best epoch; True when ``train.patience`` says stop."""
        v = self.validation
        value = record["val_criterion"]
        v["curve"].append([epoch, step, value])
        if v["best"] is None or value < v["best"]:
            v["best"], v["best_epoch"] = value, epoch
        stale = sum(1 for e, _, _ in v["curve"] if e > v["best_epoch"])
        patience = self.recipe.train.patience
        stop = bool(patience) and stale >= patience
        if self.rank == 0:
            self.log(f"validation after epoch {epoch}: held-out criterion {value:.4f} (best {v['best']:.4f} at "
                     f"epoch {v['best_epoch']})")
            if stop:
                self.log(f"stopped after epoch {epoch} of {self.recipe.train.epochs}: the held-out criterion has "
                         f"not improved for {patience} validation(s) (train.patience)")
        if stop:
            v["stopped"] = epoch
        return stop

    def _loader(self, pairs: UnalignedPairs, epoch: int, start_step: int) -> DataLoader:
        pairs.set_epoch(epoch)
        cfg = self.recipe.train
        per_step = cfg.batch_size * self.world
        positions = [p for p in range(start_step * per_step, self.steps_per_epoch * per_step)
                     if p % self.world == self.rank]
        # The loader draws its workers' base seed from this generator, not from torch's global one: a loader made
        # mid-epoch on resume would otherwise take one more draw from the global generator than the run it resumes.
        seeds = torch.Generator().manual_seed(self.recipe.seed * 1_000_003 + epoch * 101 + self.rank)
        return DataLoader(Subset(pairs, positions), batch_size=cfg.batch_size, shuffle=False,
                          num_workers=cfg.num_workers, drop_last=True,
                          pin_memory=self.device.type == "cuda", generator=seeds)

    def _lr_factor(self, epoch: int) -> float:
        cfg = self.recipe.train
        constant = cfg.epochs - cfg.decay_epochs
        # CycleGAN's "linear" policy: 1 - max(0, e + 1 - n_epochs) / (n_epochs_decay + 1), e counted from 0.
        return 1.0 - max(0, epoch + 1 - constant) / float(cfg.decay_epochs + 1)

    # ------------------------------------------------------------------------------------------ the loop
    def fit(self) -> nn.Module:
        """Train, and return the method (on this trainer's device, in eval mode).

        Raises:
            TrainingError: when a loss becomes NaN or infinite (the last good checkpoint is kept).
            CheckpointError: when ``resume`` is set and the checkpoint is missing or does not match, or when a
                checkpoint cannot be written.
            Interrupted: after SIGINT or SIGTERM, once the checkpoint of the last finished step is written.
        """
        self._init_distributed()
        r, cfg = self.recipe, self.recipe.train
        if self.rank == 0:
            self.log(self.fast_paths())
        method = place_method(build_method(r), r, self.device)
        # Python's and NumPy's global generators too (a plugin's loss or transform may draw from them), per
        # process; they are checkpointed with torch's, so a resumed run continues them.
        random.seed(r.seed * 1000 + self.rank)
        np.random.seed((r.seed * 1000 + self.rank) % 2 ** 32)
        # Losses live on the run's device: a loss may hold buffers or a frozen network (a perceptual loss's backbone).
        losses = build_losses(r, self.device)
        for i, (_, _, loss) in enumerate(losses):
            loss.seed_state(r.seed * 1000 + i * 10 + self.rank * 100_003)
        gen_step, disc_step = GeneratorStep(method, losses), DiscriminatorStep(method, losses)
        self.method = method
        if not method.trainable or cfg.epochs == 0:
            return method.eval()
        pairs = self._data()
        g_params = [p for p in gen_step.parameters() if p.requires_grad]
        d_params = [p for p in disc_step.parameters() if p.requires_grad]
        opt_g = make_adam(g_params, device=self.device, **cfg.adam("generator"))
        opt_d = make_adam(d_params, device=self.device, **cfg.adam("discriminator")) \
            if d_params and disc_step.losses else None
        sched_g = torch.optim.lr_scheduler.LambdaLR(opt_g, self._lr_factor)
        sched_d = torch.optim.lr_scheduler.LambdaLR(opt_d, self._lr_factor) if opt_d else None
        scaler_g = torch.amp.GradScaler(self.device.type, enabled=self.precision.uses_scaler)
        scaler_d = torch.amp.GradScaler(self.device.type, enabled=self.precision.uses_scaler)
        step = 0
        self.validation = {"curve": [], "best": None, "best_epoch": None, "stopped": None}
        if self.resume:
            step = self._restore(method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d)
        if self.validation["stopped"] is not None:
            if self.rank == 0:
                self.log(f"the run stopped after epoch {self.validation['stopped']} on its held-out criterion "
                         f"(train.patience); nothing left to train")
            return method.eval()
        run_g, run_d = gen_step, disc_step
        if self.world > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            # A recipe's losses may leave a net out (FDN without place_domain never runs D_place; MDI with only
            # domain + triplet_divs never runs a generator): DDP then has to look for the unused parameters.
            ddp = dict(device_ids=ids, broadcast_buffers=False, find_unused_parameters=True)
            run_g = nn.parallel.DistributedDataParallel(gen_step, **ddp)
            if opt_d:
                run_d = nn.parallel.DistributedDataParallel(disc_step, **ddp)
        total_steps = cfg.epochs * self.steps_per_epoch
        writer = self.rank == 0
        if writer:
            self.run.write_recipe(r)
        self._state = (method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d)
        progress = TrainProgress(total_steps, step, enabled=self.show_progress and writer, console=self.console)
        self._stop = _StopRequest()
        loggers = RunLoggers.for_recipe(self.run_dir, r, start_step=step, enabled=writer)
        loggers.recipe_text(dump_recipe(r))
        callbacks = self.callbacks if writer else []
        log_sums: dict[str, float] = {}
        log_counts: dict[str, int] = {}  # terms are averaged over the steps that computed them
        log_count, t_log = 0, time.perf_counter()
        names = r.domain_names
        checked_range = False
        method.train()
        with progress, self._stop, loggers:
            for callback in callbacks:
                callback.on_fit_start(self, step)
            while step < total_steps:
                epoch, in_epoch = divmod(step, self.steps_per_epoch)
                for x_a, x_b, pair in self._loader(pairs, epoch, in_epoch):
                    if not checked_range:
                        self._check_range(x_a, x_b, pair)
                        checked_range = True
                    x_a, x_b = self._to_device(x_a), self._to_device(x_b)
                    domains = (names[int(pair[0, 0])], names[int(pair[0, 1])])
                    if step % cfg.critic_steps == 0:
                        # Generator update, discriminators frozen.
                        if opt_d:
                            _set_requires_grad(disc_step, False)
                        with self.precision.autocast():
                            total, terms, ctx = run_g(x_a, x_b, domains)
                        value = self._update(total, terms, scaler_g, opt_g, step)
                    else:
                        # A discriminator-only step: the tensors its losses read, computed without a graph.
                        total, value, terms = None, None, {}
                        ctx = method.context(x_a, x_b, domains)
                        with torch.no_grad(), self.precision.autocast():
                            for _, _, loss in disc_step.losses:
                                for tensor in loss.needs_for(loss.config):
                                    getattr(ctx, tensor)
                    if opt_d:
                        _set_requires_grad(disc_step, True)
                        with self.precision.autocast():
                            d_total, d_terms = run_d(ctx)
                        self._update(d_total, d_terms, scaler_d, opt_d, step)
                        terms = {**terms, **d_terms}
                    step += 1
                    if value is not None:
                        terms = {**terms, "G_total": value}
                    for k, v in terms.items():
                        log_sums[k] = log_sums.get(k, 0.0) + float(v)
                        log_counts[k] = log_counts.get(k, 0) + 1
                    log_count += 1
                    if writer and cfg.sample_every and step % cfg.sample_every == 0:
                        grid = self._save_visuals(method, ctx, step)
                        loggers.image(step, grid)
                        for callback in callbacks:
                            callback.on_sample(self, step, grid)
                    # Release this step's tensors now rather than when the next forward pass replaces them.
                    del ctx, total
                    if step % cfg.log_every == 0 or step == total_steps:
                        elapsed = time.perf_counter() - t_log
                        record = {"step": step, "epoch": epoch + 1, "lr": opt_g.param_groups[0]["lr"],
                                  **{k: v / log_counts[k] for k, v in log_sums.items()},
                                  "pairs_per_s": log_count * cfg.batch_size * self.world / max(elapsed, 1e-9)}
                        if writer:
                            self.run.append_record(record)
                        progress.update(step, record)
                        loggers.scalars(step, record)
                        log_sums, log_counts, log_count, t_log = {}, {}, 0, time.perf_counter()
                    else:
                        progress.update(step)
                    end_of_epoch = step % self.steps_per_epoch == 0
                    stop_early = False
                    if end_of_epoch:
                        sched_g.step()
                        if sched_d:
                            sched_d.step()
                        if self.held_out is not None and (epoch + 1) % cfg.validate_every == 0:
                            record = self._validate(method, losses)
                            stop_early = self._after_validation(epoch + 1, step, record)
                            record = {"step": step, "epoch": epoch + 1, **record}
                            if writer:
                                self.run.append_record(record)
                            loggers.scalars(step, record)
                    saved = step % cfg.checkpoint_every == 0 or end_of_epoch
                    if saved:
                        self.save(step, finished=step == total_steps or stop_early)
                    signum = self._stop_signal()
                    if signum is not None:
                        if not saved:
                            self.save(step, finished=step == total_steps)
                        name = signal.Signals(signum).name
                        raise Interrupted(f"stopped by {name} after step {step} of {total_steps}; checkpoint "
                                          f"{self.checkpoint_path} written (continue with --resume)", signum)
                    if end_of_epoch or step == self.stop_at_step:
                        break
                if step == self.stop_at_step or self.validation["stopped"] is not None:
                    break
            for callback in callbacks:
                callback.on_fit_end(self, step)
        if writer and self.held_out is not None and self.validation["stopped"] is None and step == total_steps:
            v = self.validation
            if v["best_epoch"] is not None and v["best_epoch"] == v["curve"][-1][0]:
                self.log(f"the budget of {cfg.epochs} epochs ended with the held-out criterion still improving "
                         f"(best {v['best']:.4f} at the last validation, epoch {v['best_epoch']})")
        if self.world > 1:
            dist.barrier()
            if self._owns_process_group:
                # Every process is past its last collective: the group it made is closed before the process
                # goes on to the task and report (rank 0) or exits, rather than at interpreter exit.
                dist.destroy_process_group()
                self._owns_process_group = False
        return method.eval()

    def _stop_signal(self) -> int | None:
        """The signal that asked to stop, agreed by every process (so all of them write the same checkpoint)."""
        signum = self._stop.signum
        if self.world > 1:
            flag = torch.tensor([signum or 0], dtype=torch.int64,
                                device=self.device if self.device.type == "cuda" else "cpu")
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            signum = int(flag.item()) or None
        return signum

    def _update(self, total: torch.Tensor, terms: dict[str, torch.Tensor], scaler: Any, opt: Any, step: int
                ) -> float:
        """One optimiser update on ``total`` (stopping the run when it is not finite); returns its value."""
        value = float(total.detach())
        if not math.isfinite(value):
            self._diverged(step, value, terms)
        scaler.scale(total).backward()
        scaler.step(opt)
        scaler.update()
        # Gradients are dropped as soon as they are spent, not kept until the next backward: they would otherwise
        # sit in memory through the other update and the next forward pass.
        opt.zero_grad(set_to_none=True)
        return value

    def _check_range(self, x_a: torch.Tensor, x_b: torch.Tensor, pair: torch.Tensor) -> None:
        """The first batch's images are in the model range [-1, 1], as data sources in [0, 1] give them (with room
        for a bicubic resize's overshoot); a source that gives 8-bit values (0-255) is said here, not trained on."""
        for x, index in ((x_a, int(pair[0, 0])), (x_b, int(pair[0, 1]))):
            low, high = float(x.min()), float(x.max())
            if not (math.isfinite(low) and math.isfinite(high)) or low < -1.5 or high > 1.5:
                spec = self.recipe.domains[index]
                raw = f"{(low + 1) / 2:.4g} to {(high + 1) / 2:.4g}"
                raise DataError(f"data source {spec.name!r} (domain {spec.domain}) gives images of values {raw}; a "
                                f"data source's images are floats in [0, 1] (8-bit values divided by 255)")

    def _to_device(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.device, non_blocking=True)
        if self.recipe.train.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def _diverged(self, step: int, value: float, terms: dict[str, torch.Tensor]) -> None:
        bad = [k for k, v in terms.items() if not math.isfinite(float(v))]
        kept = f"the last good checkpoint is {self.checkpoint_path}" if self.checkpoint_path.exists() \
            else "no checkpoint had been written yet"
        raise TrainingError(f"training stopped at step {step + 1}: the loss became {value} "
                            f"(non-finite terms: {', '.join(bad) or 'the total'}); {kept}. "
                            f"Try a lower train.lr or train.precision=fp32.")

    # ------------------------------------------------------------------------------------- checkpoints
    def _own_state(self, method: nn.Module, losses) -> dict[str, Any]:
        """What differs between the processes of a data-parallel run: RNG states, the losses' state (image pools
        and their generators) and the nets' buffers."""
        return {"rng": rng_state(), "losses": {name: loss.extra_state_dict() for name, _, loss in losses},
                "buffers": {k: v.detach().cpu() for k, v in method.named_buffers()}}

    def save(self, step: int, finished: bool = False) -> None:
        """Write the checkpoint of ``step`` (every process calls it: each one's own state goes in)."""
        method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d = self._state
        own = self._own_state(method, losses)
        ranks = None
        if self.world > 1:
            ranks = [None] * self.world if self.rank == 0 else None
            dist.gather_object(own, ranks, dst=0)
        if self.rank != 0:
            return
        state = {
            "step": step,
            "steps_per_epoch": self.steps_per_epoch,
            "finished": finished,
            "method_name": self.recipe.method.name,
            "method": {k: v.detach().cpu() for k, v in method.state_dict().items()},
            "opt_g": opt_g.state_dict(),
            "opt_d": opt_d.state_dict() if opt_d else {},
            "sched_g": sched_g.state_dict(),
            "sched_d": sched_d.state_dict() if sched_d else {},
            "scaler_g": scaler_g.state_dict(),
            "scaler_d": scaler_d.state_dict(),
            "losses": own["losses"],
            "loss_params": {name: {k: v.detach().cpu() for k, v in params.items()}
                            for name, _, loss in losses if (params := trainable_loss_parameters(loss))},
            "rng": own["rng"],
            "schedule": {"epochs": self.recipe.train.epochs, "decay_epochs": self.recipe.train.decay_epochs},
            "validation": self.validation,
        }
        if ranks is not None:
            state["ranks"] = ranks
        save_checkpoint(self.checkpoint_path, state)

    def _read_checkpoint(self) -> dict[str, Any]:
        """``last.pt``, or ``previous.pt`` when ``last.pt`` cannot be read (said in one line); the unreadable file
        is moved aside as ``last.pt.bad`` so the next checkpoint does not replace the good previous one."""
        try:
            return load_checkpoint(self.checkpoint_path, map_location="cpu")
        except CheckpointError as exc:
            prev = previous_path(self.checkpoint_path)
            if not prev.is_file():
                raise
            state = load_checkpoint(prev, map_location="cpu")
            if self.world > 1:
                dist.barrier()  # every process has read it before the bad file moves
            if self.rank == 0:
                if self.checkpoint_path.exists():
                    os.replace(self.checkpoint_path, self.checkpoint_path.with_name(self.checkpoint_path.name + ".bad"))
                self.log(f"{exc}; resuming from the previous checkpoint {prev} (step {state.get('step')}); the "
                         f"unreadable file is kept as {self.checkpoint_path.name}.bad")
            return state

    def _restore(self, method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d) -> int:
        state = self._read_checkpoint()
        if state.get("method_name") != self.recipe.method.name:
            raise CheckpointError(f"{self.checkpoint_path} was written by method {state.get('method_name')!r}, "
                                  f"not {self.recipe.method.name!r}")
        if state.get("steps_per_epoch") != self.steps_per_epoch:
            raise CheckpointError(f"{self.checkpoint_path} has {state.get('steps_per_epoch')} steps per epoch but "
                                  f"this recipe gives {self.steps_per_epoch}; resume with the run's own recipe")
        step = int(state["step"])
        cfg = self.recipe.train
        if step > cfg.epochs * self.steps_per_epoch:
            raise CheckpointError(f"{self.checkpoint_path} is at step {step}, past the {cfg.epochs} epoch(s) "
                                  f"({cfg.epochs * self.steps_per_epoch} steps) of train.epochs={cfg.epochs}; "
                                  f"resume with at least {math.ceil(step / self.steps_per_epoch)} epochs")
        try:
            method.load_state_dict(state["method"])
        except RuntimeError as exc:
            raise CheckpointError(f"{self.checkpoint_path} does not fit this recipe's nets: "
                                  f"{str(exc).splitlines()[0]}") from None
        own = {"rng": state["rng"], "losses": state["losses"], "buffers": None}
        ranks = state.get("ranks")
        if self.world > 1:
            if ranks is None or len(ranks) != self.world:
                raise CheckpointError(f"{self.checkpoint_path} holds the state of "
                                      f"{len(ranks) if ranks else 1} process(es), not of this run's {self.world}")
            own = ranks[self.rank]
        opt_g.load_state_dict(state["opt_g"])
        if opt_d:
            opt_d.load_state_dict(state["opt_d"])
        sched_g.load_state_dict(state["sched_g"])
        if sched_d:
            sched_d.load_state_dict(state["sched_d"])
        scaler_g.load_state_dict(state["scaler_g"])
        scaler_d.load_state_dict(state["scaler_d"])
        if own["buffers"]:
            with torch.no_grad():
                for k, buf in method.named_buffers():
                    if k in own["buffers"]:
                        buf.copy_(own["buffers"][k])
        for name, _, loss in losses:
            if own["losses"].get(name):
                loss.load_extra_state_dict(own["losses"][name])
            params = trainable_loss_parameters(loss)
            saved = state.get("loss_params", {}).get(name, {})
            if set(params) != set(saved):
                raise CheckpointError(f"{self.checkpoint_path} holds parameters {sorted(saved)} of loss {name!r}, "
                                      f"which this recipe's loss has as {sorted(params)}")
            with torch.no_grad():
                for k, p in params.items():
                    p.copy_(saved[k])
        saved_validation = state.get("validation") or {}
        for key in self.validation:
            if key in saved_validation:
                self.validation[key] = saved_validation[key]
        self._resume_schedule(state.get("schedule"), step, [s for s in (sched_g, sched_d) if s])
        set_rng_state(own["rng"])
        return step

    def _resume_schedule(self, saved: dict[str, int] | None, step: int, schedulers: list) -> None:
        """A resumed run whose ``train.epochs`` / ``decay_epochs`` changed takes the new schedule from the epoch
        it is in (its learning rate set now, not at the next epoch's end), and says so in one line."""
        cfg = self.recipe.train
        if not saved or (saved["epochs"], saved["decay_epochs"]) == (cfg.epochs, cfg.decay_epochs):
            return
        epoch = step // self.steps_per_epoch
        factor = self._lr_factor(epoch)
        for sched in schedulers:
            for group, base in zip(sched.optimizer.param_groups, sched.base_lrs):
                group["lr"] = base * factor
            sched._last_lr = [g["lr"] for g in sched.optimizer.param_groups]
        spe, base = self.steps_per_epoch, schedulers[0].base_lrs[0]
        decay_from = (cfg.epochs - cfg.decay_epochs) * spe
        total = cfg.epochs * spe
        if not cfg.decay_epochs:
            shape = f"constant at {base:g} to step {total}"
        elif step < decay_from:
            shape = f"constant at {base:g} to step {decay_from}, then decaying linearly each epoch to step {total}"
        else:
            shape = f"decaying linearly each epoch from step {decay_from} to step {total}"
        self.log(f"schedule changed on resume (train.epochs {saved['epochs']} -> {cfg.epochs}, train.decay_epochs "
                 f"{saved['decay_epochs']} -> {cfg.decay_epochs}): from step {step} the learning rate is "
                 f"{base * factor:g}, {shape}")

    def _save_visuals(self, method: nn.Module, ctx: Any, step: int) -> Path:
        with torch.no_grad():
            rows = [t.detach().float().cpu() for t in method.visuals(ctx)]
        return save_grid(rows, self.run.sample_grid(step))


def load_method(recipe: Recipe, run_dir: str | Path, device: torch.device | str = "cpu") -> nn.Module:
    """The trained method of a run directory, from its last checkpoint, in eval mode.

    The nets take the memory format they trained in (``train.channels_last``), as the method that ``fit`` hands
    its task has: reduced-precision convolutions round differently per layout, so a contiguous copy would encode
    bf16 runs slightly differently and ``domadapt eval`` would not reproduce the fit's table.

    Raises:
        CheckpointError: when the run has no checkpoint or it does not fit the recipe's nets.
    """
    method = build_method(recipe)
    if not method.trainable:
        return method.to(device).eval()
    path = RunDir(run_dir).last_checkpoint
    state = load_checkpoint(path, map_location="cpu")
    try:
        method.load_state_dict(state["method"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path} does not fit this recipe's nets: {str(exc).splitlines()[0]}") from None
    return place_method(method, recipe, device).eval()
