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
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Subset

from ..data.unaligned import UnalignedPairs
from ..errors import CheckpointError, DataError, Interrupted, TrainingError
from ..nets.winograd import computes_winograd
from ..optim import FUSED_ADAM_DEVICES, make_adam
from ..recipe import Recipe
from ..rundir import RunDir
from .callbacks import Callback, standard_callbacks
from .checkpoint import load_checkpoint
from .layout import LayoutChoice, measure_channels_last
from .precision import Precision, describe_device, resolve_device, resolve_precision, skip_unusable_triton
from .progress import TrainProgress
from .state import Checkpoints, TrainState
from .steps import (DiscriminatorStep, GeneratorStep, build_losses, build_method, place_method, set_requires_grad,
                    trainable_loss_parameters)
from .validation import HeldOutValidation
from .visuals import save_grid

__all__ = ["Trainer", "build_method", "build_losses", "place_method", "trainable_loss_parameters", "GeneratorStep",
           "DiscriminatorStep", "load_method", "make_adam"]


class Trainer(Checkpoints, HeldOutValidation):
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
        callbacks: :class:`~domadapt.train.callbacks.Callback` objects called at fixed points of the fit, on the
            writing process only unless a callback says ``every_process``; default: the standard ones
            (:func:`~domadapt.train.callbacks.standard_callbacks`: stopping on SIGINT / SIGTERM, the recipe's
            loggers). The API passes those and the live report.
        keep_process_group: in a data-parallel run, leave the process group that :meth:`fit` starts open after
            training, for a task that trains its heads over every process; :meth:`close_process_group` closes it.
    """

    def __init__(self, recipe: Recipe, run_dir: str | Path, resume: bool = False, show_progress: bool = True,
                 console: Any = None, stop_at_step: int | None = None, log: Any = None,
                 callbacks: list[Callback] | tuple[Callback, ...] | None = None, keep_process_group: bool = False):
        self.stop_at_step = stop_at_step
        self.keep_process_group = keep_process_group
        self.log = log or print
        self.callbacks = list(standard_callbacks(recipe, run_dir) if callbacks is None else callbacks)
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
        # train.channels_last: auto is resolved when fit builds the nets (_choose_layout)
        self.layout = LayoutChoice(cfg.channels_last is True, "train.channels_last")
        self.checkpoint_path = self.run.last_checkpoint

    def fast_paths(self) -> str:
        """One line saying which precision and which fast paths this run takes, and why (``fit`` logs it)."""
        cfg, p = self.recipe.train, self.precision
        layout = ("channels_last auto (measured, or kept from the checkpoint, before the first step)"
                  if cfg.channels_last == "auto" else
                  f"channels_last {'on' if cfg.channels_last else 'off'} (train.channels_last)")
        parts = [p.describe(), layout,
                 "fused Adam" if self.device.type in FUSED_ADAM_DEVICES else "Adam (no fused kernel on this device)"]
        if cfg.convolution != "direct":
            parts.append(f"3x3 convolutions by {cfg.convolution} (train.convolution)"
                         if computes_winograd(cfg.convolution, self.device.type, p.name) else
                         f"train.convolution: {cfg.convolution} asked for, but it computes only in fp32 on the CPU: "
                         f"3x3 convolutions direct")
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
        if r.data.paired and len(domains[0]) != len(domains[1]):
            a, b = r.domain_names[:2]
            raise DataError(f"data.paired: the train splits of domain {a!r} ({len(domains[0])} images) and domain "
                            f"{b!r} ({len(domains[1])}) differ in length; paired domains need item i of each to show "
                            f"the same scene")
        if cfg.val_fraction:
            domains, held = self._hold_out(domains)
            # Validation pairs: the held-out images at the recipe's size, centre crops of the same resize (the
            # crop is drawn from the pairs' own generator, fixed by the seed), no flips and no augmentations.
            self.held_out = UnalignedPairs(held[0], held[1], r.data.image_size, r.data.load_size, False,
                                           r.data.channels, r.seed, None, r.data.interpolation, more=held[2:],
                                           step_size=cfg.batch_size, paired=r.data.paired)
            self.held_out.set_epoch(0)
        pairs = UnalignedPairs(domains[0], domains[1], r.data.image_size, r.data.load_size, r.data.flip,
                               r.data.channels, r.seed, length, r.data.interpolation, more=domains[2:],
                               step_size=per_step, transforms=transforms, paired=r.data.paired)
        # Whole steps only: every process takes the same number of batches.
        self.steps_per_epoch = max(1, len(pairs) // per_step)
        return pairs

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
        method = build_method(r).to(self.device)  # in its layout below, once that is chosen
        # Python's and NumPy's global generators too (a plugin's loss or transform may draw from them), per
        # process; they are checkpointed with torch's, so a resumed run continues them.
        random.seed(r.seed * 1000 + self.rank)
        np.random.seed((r.seed * 1000 + self.rank) % 2 ** 32)
        # Losses live on the run's device: a loss may hold buffers or a frozen network (a perceptual loss's backbone).
        losses = build_losses(r, self.device)
        for i, (_, _, loss) in enumerate(losses):
            loss.seed_state(r.seed * 1000 + i * 10 + self.rank * 100_003)
        # A resumed run's checkpoint, read once: the layout it trained in, then the rest of its state.
        saved = self._read_checkpoint() if self.resume and method.trainable and cfg.epochs else None
        self.layout = self._choose_layout(method, losses, saved)
        method = place_method(method, r, self.device, channels_last=self.layout.channels_last)
        gen_step, disc_step = GeneratorStep(method, losses), DiscriminatorStep(method, losses)
        self.method = method
        if not method.trainable or cfg.epochs == 0:
            return method.eval()
        pairs = self._data()
        self._state = self._new_state(method, losses, gen_step, disc_step)
        step = 0
        self.validation = {"curve": [], "best": None, "best_epoch": None, "stopped": None}
        if saved is not None:
            step = self._restore(saved, *self._state)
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
            with warnings.catch_warnings():
                # torch 2.14 names broadcast_buffers deprecated; its replacement (forward_sync_buffers=False) still
                # copies rank 0's buffers to every process at construction, which would overwrite the per-process
                # buffers a resumed run has just loaded (batch-norm statistics), so the old flag stays until torch
                # has the init_sync_buffers it announces.
                warnings.filterwarnings("ignore", message="`broadcast_buffers` is deprecated", category=FutureWarning)
                run_g = nn.parallel.DistributedDataParallel(gen_step, **ddp)
                if self._state.opt_d:
                    run_d = nn.parallel.DistributedDataParallel(disc_step, **ddp)
        if self.rank == 0:
            self.run.write_recipe(r)
        step = self._loop(pairs, step, run_g, run_d, disc_step)
        if self.rank == 0 and self.held_out is not None and self.validation["stopped"] is None \
                and step == cfg.epochs * self.steps_per_epoch:
            v = self.validation
            if v["best_epoch"] is not None and v["best_epoch"] == v["curve"][-1][0]:
                self.log(f"the budget of {cfg.epochs} epochs ended with the held-out criterion still improving "
                         f"(best {v['best']:.4f} at the last validation, epoch {v['best_epoch']})")
        if self.world > 1:
            dist.barrier()
            if not self.keep_process_group:
                self.close_process_group()
        return method.eval()

    def close_process_group(self) -> None:
        """Close the process group this trainer started, once every process is past its last collective: before
        the process goes on to the task and report (rank 0) or exits, rather than at interpreter exit. Nothing
        where it started none or closed it already."""
        if self._owns_process_group and dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()
        self._owns_process_group = False

    def _new_state(self, method: nn.Module, losses: list, gen_step: GeneratorStep, disc_step: DiscriminatorStep
                   ) -> TrainState:
        """Fresh optimisers (Adam per group of nets), the learning-rate schedules and gradient scalers."""
        cfg = self.recipe.train
        g_params = [p for p in gen_step.parameters() if p.requires_grad]
        d_params = [p for p in disc_step.parameters() if p.requires_grad]
        opt_g = make_adam(g_params, device=self.device, **cfg.adam("generator"))
        opt_d = make_adam(d_params, device=self.device, **cfg.adam("discriminator")) \
            if d_params and disc_step.losses else None
        sched_g = torch.optim.lr_scheduler.LambdaLR(opt_g, self._lr_factor)
        sched_d = torch.optim.lr_scheduler.LambdaLR(opt_d, self._lr_factor) if opt_d else None
        scaler_g = torch.amp.GradScaler(self.device.type, enabled=self.precision.uses_scaler)
        scaler_d = torch.amp.GradScaler(self.device.type, enabled=self.precision.uses_scaler)
        return TrainState(method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d)

    def _loop(self, pairs: UnalignedPairs, step: int, run_g: nn.Module, run_d: nn.Module,
              disc_step: DiscriminatorStep) -> int:
        """The steps from ``step`` to the end of the budget (or early stopping, or ``stop_at_step``); returns the
        step it ended at."""
        cfg, names = self.recipe.train, self.recipe.domain_names
        method, opt_g = self._state.method, self._state.opt_g
        total_steps = cfg.epochs * self.steps_per_epoch
        writer = self.rank == 0
        progress = TrainProgress(total_steps, step, enabled=self.show_progress and writer, console=self.console)
        callbacks = [c for c in self.callbacks if writer or c.every_process]
        averages = _TermAverages()
        checked_range = False
        method.train()
        with progress:
            try:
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
                        value, terms, ctx = self._updates(step, x_a, x_b, domains, run_g, run_d, disc_step)
                        step += 1
                        averages.add(terms if value is None else {**terms, "G_total": value})
                        if writer and cfg.sample_every and step % cfg.sample_every == 0:
                            grid = self._save_visuals(method, ctx, step)
                            for callback in callbacks:
                                callback.on_sample(self, step, grid)
                        # Release this step's tensors now rather than when the next forward pass replaces them.
                        del ctx
                        if step % cfg.log_every == 0 or step == total_steps:
                            record = {"step": step, "epoch": epoch + 1, "lr": opt_g.param_groups[0]["lr"],
                                      **averages.take(cfg.batch_size * self.world)}
                            self._record(step, record, callbacks)
                            progress.update(step, record)
                        else:
                            progress.update(step)
                        if self._after_step(step, epoch, callbacks) or step == self.stop_at_step:
                            break
                    if step == self.stop_at_step or self.validation["stopped"] is not None:
                        break
                for callback in callbacks:
                    callback.on_fit_end(self, step)
            finally:
                for callback in callbacks:
                    callback.on_close(self)
        return step

    def _updates(self, step: int, x_a: torch.Tensor, x_b: torch.Tensor, domains: tuple[str, str],
                 run_g: nn.Module, run_d: nn.Module, disc_step: DiscriminatorStep):
        """One step's updates: the generator side's (every ``train.critic_steps`` steps, discriminators frozen),
        then the discriminators'. Returns the generator objective's value (``None`` on a discriminator-only
        step), every term, and the step's context."""
        method, opt_g, opt_d = self._state.method, self._state.opt_g, self._state.opt_d
        if step % self.recipe.train.critic_steps == 0:
            # Generator update, discriminators frozen.
            if opt_d:
                set_requires_grad(disc_step, False)
            with self.precision.autocast():
                total, terms, ctx = run_g(x_a, x_b, domains)
            value = self._update(total, terms, self._state.scaler_g, opt_g, step)
            del total
        else:
            # A discriminator-only step: the tensors its losses read, computed without a graph.
            value, terms = None, {}
            ctx = method.context(x_a, x_b, domains)
            with torch.no_grad(), self.precision.autocast():
                for _, _, loss in disc_step.losses:
                    for tensor in loss.needs_for(loss.config):
                        getattr(ctx, tensor)
        if opt_d:
            set_requires_grad(disc_step, True)
            with self.precision.autocast():
                d_total, d_terms = run_d(ctx)
            self._update(d_total, d_terms, self._state.scaler_d, opt_d, step)
            terms = {**terms, **d_terms}
        return value, terms, ctx

    def _record(self, step: int, record: dict[str, Any], callbacks: list[Callback]) -> None:
        """A line of ``metrics.jsonl`` (written by the writing process), then the callbacks told of it."""
        if self.rank == 0:
            self.run.append_record(record)
        for callback in callbacks:
            callback.on_record(self, step, record)

    def _after_step(self, step: int, epoch: int, callbacks: list[Callback]) -> bool:
        """The end of a step: at an epoch's end the schedules' step and the held-out validation; the checkpoint
        when one is due; a stop that a callback asked for (:class:`Interrupted` once the checkpoint is written).
        True when the epoch is over (its end, or early stopping)."""
        cfg = self.recipe.train
        total_steps = cfg.epochs * self.steps_per_epoch
        end_of_epoch = step % self.steps_per_epoch == 0
        stop_early = False
        if end_of_epoch:
            self._state.sched_g.step()
            if self._state.sched_d:
                self._state.sched_d.step()
            if self.held_out is not None and (epoch + 1) % cfg.validate_every == 0:
                record = self._validate(self._state.method, self._state.losses)
                stop_early = self._after_validation(epoch + 1, step, record)
                self._record(step, {"step": step, "epoch": epoch + 1, **record}, callbacks)
        saved = step % cfg.checkpoint_every == 0 or end_of_epoch
        if saved:
            self.save(step, finished=step == total_steps or stop_early)
        signum = self._stop_signal(callbacks)
        if signum is not None:
            if not saved:
                self.save(step, finished=step == total_steps)
            name = signal.Signals(signum).name
            raise Interrupted(f"stopped by {name} after step {step} of {total_steps}; checkpoint "
                              f"{self.checkpoint_path} written (continue with --resume)", signum)
        return end_of_epoch

    def _stop_signal(self, callbacks: list[Callback]) -> int | None:
        """The signal that a callback asked to stop with, agreed by every process (so all of them write the same
        checkpoint)."""
        signum = next((s for c in callbacks if (s := c.stop_requested(self)) is not None), None)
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
        """The first batch's images are in the model range [-1, 1], as datasets in [0, 1] give them (with room
        for a bicubic resize's overshoot); a source that gives 8-bit values (0-255) is said here, not trained on."""
        for x, index in ((x_a, int(pair[0, 0])), (x_b, int(pair[0, 1]))):
            low, high = float(x.min()), float(x.max())
            if not (math.isfinite(low) and math.isfinite(high)) or low < -1.5 or high > 1.5:
                spec = self.recipe.domains[index]
                raw = f"{(low + 1) / 2:.4g} to {(high + 1) / 2:.4g}"
                raise DataError(f"dataset {spec.name!r} (domain {spec.domain}) gives images of values {raw}; a "
                                f"dataset's images are floats in [0, 1] (8-bit values divided by 255)")

    def _to_device(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.device, non_blocking=True)
        if self.layout.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def _choose_layout(self, method: nn.Module, losses: list, saved: dict[str, Any] | None) -> LayoutChoice:
        """The layout this fit trains in: the recipe's, or with ``train.channels_last: auto`` the one kept in the
        checkpoint a resumed run read (``saved``) or measured now (:func:`~domadapt.train.layout.measure_channels_last`;
        rank 0 measures and every process takes its choice)."""
        cfg = self.recipe.train
        if cfg.channels_last != "auto":
            return LayoutChoice(bool(cfg.channels_last), "train.channels_last")
        if saved is not None and saved.get("channels_last") is not None:
            return LayoutChoice(bool(saved["channels_last"]), "kept from the run's checkpoint")
        if not method.trainable or cfg.epochs == 0:
            return LayoutChoice(False, "nothing to train")
        choice = None
        if self.rank == 0:
            shape = (cfg.batch_size, self.recipe.data.channels, *self.recipe.data.hw)
            # one pair of the recipe's domains, as a step has (a multi-domain recipe's first two)
            choice = measure_channels_last(method, losses, (shape, shape), self.device, self.precision,
                                           domains=tuple(self.recipe.domain_names[:2]))
            self.log(f"layout: {choice.describe()} (train.channels_last: auto)")
        if self.world > 1:
            box = [choice]
            dist.broadcast_object_list(box, src=0)
            choice = box[0]
        return choice

    def _diverged(self, step: int, value: float, terms: dict[str, torch.Tensor]) -> None:
        bad = [k for k, v in terms.items() if not math.isfinite(float(v))]
        kept = f"the last good checkpoint is {self.checkpoint_path}" if self.checkpoint_path.exists() \
            else "no checkpoint had been written yet"
        raise TrainingError(f"training stopped at step {step + 1}: the loss became {value} "
                            f"(non-finite terms: {', '.join(bad) or 'the total'}); {kept}. "
                            f"Try a lower train.lr or train.precision=fp32.")

    def _save_visuals(self, method: nn.Module, ctx: Any, step: int) -> Path:
        with torch.no_grad():
            rows = [t.detach().float().cpu() for t in method.visuals(ctx)]
        return save_grid(rows, self.run.sample_grid(step))


class _TermAverages:
    """The logged terms between two ``metrics.jsonl`` lines: each averaged over the steps that computed it, and the
    pairs per second over the wall time since the last line."""

    def __init__(self):
        self._start()

    def _start(self) -> None:
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.steps, self.t0 = 0, time.perf_counter()

    def add(self, terms: dict[str, Any]) -> None:
        for k, v in terms.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
            self.counts[k] = self.counts.get(k, 0) + 1
        self.steps += 1

    def take(self, pairs_per_step: int) -> dict[str, float]:
        """The averages and the pairs per second, starting a new interval."""
        elapsed = time.perf_counter() - self.t0
        out = {**{k: v / self.counts[k] for k, v in self.sums.items()},
               "pairs_per_s": self.steps * pairs_per_step / max(elapsed, 1e-9)}
        self._start()
        return out


def load_method(recipe: Recipe, run_dir: str | Path, device: torch.device | str = "cpu") -> nn.Module:
    """The trained method of a run directory, from its last checkpoint, in eval mode.

    The nets take the memory format they trained in (``train.channels_last``, or the layout the checkpoint says
    a run with ``auto`` chose), as the method that ``fit`` hands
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
    kept = state.get("channels_last")
    return place_method(method, recipe, device, channels_last=None if kept is None else bool(kept)).eval()
