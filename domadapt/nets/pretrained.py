"""Published timm weights found in the local caches only: nothing is ever downloaded at run time.

Used by the perceptual loss (``domadapt.losses.perceptual``) and by plugins that build timm backbones (the place
recognition plugin's NetVLAD trunk), so a missing file is reported the same way everywhere.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["find_pretrained_weights"]


def find_pretrained_weights(backbone: str) -> tuple[Path | None, list[str]]:
    """The locally cached file of ``backbone``'s published timm weights, without any network access.

    Looks in the Hugging Face hub cache (``try_to_load_from_cache`` reads the cache folder only) and in torch hub's
    ``checkpoints`` folder, where timm's older URL downloads go.

    Returns:
        the file or ``None``, and the places looked in (for messages).
    """
    import timm

    looked: list[str] = []
    try:
        cfg = timm.models.get_pretrained_cfg(backbone)
    except (RuntimeError, KeyError, ValueError):
        cfg = None
    if cfg is None:
        return None, looked
    if cfg.hf_hub_id:
        from huggingface_hub import constants, try_to_load_from_cache

        names = [cfg.hf_hub_filename] if cfg.hf_hub_filename else ["model.safetensors", "pytorch_model.bin"]
        looked.append(f"{constants.HF_HUB_CACHE}/models--{cfg.hf_hub_id.replace('/', '--')} ({', '.join(names)})")
        for name in names:
            found = try_to_load_from_cache(cfg.hf_hub_id, name, cache_dir=constants.HF_HUB_CACHE)
            if isinstance(found, str) and os.path.isfile(found):
                return Path(found), looked
    if cfg.url:
        path = Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(cfg.url)
        looked.append(str(path))
        if path.is_file():
            return path, looked
    return None, looked
