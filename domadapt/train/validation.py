"""The held-out criterion of a fit (``train.val_fraction``): each domain's train split cut into train and held-out
images, the criterion (the weighted sum of the losses that need no discriminator and hold no state, averaged over
the held-out pairs) after every ``train.validate_every`` epochs, its curve and best epoch, and early stopping after
``train.patience`` validations without a gain.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.data import DataLoader, Subset

from ..errors import DataError
from .checkpoint import rng_state, set_rng_state

__all__ = ["HeldOutValidation"]


class HeldOutValidation:
    """The trainer's held-out validation (a part of :class:`~domadapt.train.trainer.Trainer`; it reads the trainer's
    recipe, its held-out pairs, device and log)."""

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
