"""A fit's state and its checkpoints: what a run holds between steps (:class:`TrainState`: the method, its losses,
both optimisers, schedulers and gradient scalers), writing it at a step and restoring it on ``--resume``.

A checkpoint holds every process's own state (its RNG states, its losses' image pools and its nets' buffers, such
as unsynchronised batch-norm statistics), so a resumed data-parallel run continues each process exactly. A resumed
run reads ``last.pt``, or ``previous.pt`` when ``last.pt`` cannot be read; a changed ``train.epochs`` /
``decay_epochs`` is taken from the epoch the run is in and said in one line.
"""

from __future__ import annotations

import math
import os
from typing import Any, NamedTuple

import torch
import torch.distributed as dist
from torch import nn

from ..errors import CheckpointError
from .checkpoint import load_checkpoint, previous_path, rng_state, save_checkpoint, set_rng_state
from .steps import trainable_loss_parameters

__all__ = ["TrainState", "Checkpoints"]


class TrainState(NamedTuple):
    """What a fit holds between steps and writes in its checkpoints."""

    method: nn.Module
    losses: list
    opt_g: Any
    opt_d: Any
    sched_g: Any
    sched_d: Any
    scaler_g: Any
    scaler_d: Any


class Checkpoints:
    """The trainer's checkpoint writing and restoring (a part of :class:`~domadapt.train.trainer.Trainer`; it reads
    the trainer's recipe, run directory, process rank and world size, steps per epoch and validation record)."""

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
            "channels_last": self.layout.channels_last,  # the layout trained in (train.channels_last: auto)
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

    def _restore(self, state, method, losses, opt_g, opt_d, sched_g, sched_d, scaler_g, scaler_d) -> int:
        """Load ``state`` (what :meth:`_read_checkpoint` read) into the fit's state; returns its step."""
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
