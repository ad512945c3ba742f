"""Unaligned sampling of two domains for the invariance learner, reproducible at every position.

As in CycleGAN's ``unaligned`` dataset, an epoch has ``max(|A|, |B|)`` pairs: domain A is walked in a shuffled
order (wrapping around when it is the smaller one) and each A image is paired with a uniformly random B image, so
no pairing is ever assumed. Every index and every augmentation draw is a function of ``(seed, epoch, position)``
alone: a run resumed from a checkpoint mid-epoch sees exactly the images the uninterrupted run would have seen,
with any number of data-loader workers or data-parallel processes.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from .transforms import augment, match_channels, to_model_range

__all__ = ["UnalignedPairs"]


def _generator(*keys: int) -> torch.Generator:
    seed = 0
    for k in keys:
        seed = (seed * 1_000_003 + int(k) + 0x9E3779B9) % (2**63 - 1)
    return torch.Generator().manual_seed(seed)


class UnalignedPairs(Dataset):
    """Pairs ``(x_a, x_b)`` of augmented images in [-1, 1] for one epoch at a time (see :meth:`set_epoch`).

    Args:
        domain_a, domain_b: datasets of ``(image in [0, 1], label)`` items; labels are ignored.
        image_size, load_size, flip: CycleGAN's ``resize_and_crop`` and flip.
        channels: images are converted to this many channels.
        seed: the recipe's seed.
        length: pairs per epoch; default ``max(|A|, |B|)``.
    """

    def __init__(self, domain_a: Dataset, domain_b: Dataset, image_size: int, load_size: int | None,
                 flip: bool, channels: int, seed: int, length: int | None = None, interpolation: str = "bilinear"):
        if len(domain_a) == 0 or len(domain_b) == 0:
            raise ValueError(f"both domains need images; got {len(domain_a)} (A) and {len(domain_b)} (B)")
        self.a, self.b = domain_a, domain_b
        self.image_size = image_size
        self.load_size = load_size or image_size
        self.flip = flip
        self.interpolation = interpolation
        self.channels = channels
        self.seed = seed
        self.length = length or max(len(domain_a), len(domain_b))
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        g = _generator(self.seed, epoch, 1)
        n_a = len(self.a)
        reps = -(-self.length // n_a)
        self.index_a = torch.cat([torch.randperm(n_a, generator=g) for _ in range(reps)])[: self.length]
        self.index_b = torch.randint(0, len(self.b), (self.length,), generator=g)

    def __len__(self) -> int:
        return self.length

    def _prepare(self, dataset: Dataset, index: int, g: torch.Generator) -> torch.Tensor:
        img, _ = dataset[index]
        img = match_channels(img, self.channels)
        return to_model_range(augment(img, self.load_size, self.image_size, self.flip, g, self.interpolation))

    def __getitem__(self, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        g = _generator(self.seed, self.epoch, 2, position)
        x_a = self._prepare(self.a, int(self.index_a[position]), g)
        x_b = self._prepare(self.b, int(self.index_b[position]), g)
        return x_a, x_b
