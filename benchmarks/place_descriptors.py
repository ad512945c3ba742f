"""Throughput of dense SIFT / DenseVLAD, side by side with VLFeat (cyvlfeat) where it is importable.

Reports (asserts nothing about time):
  * dense SIFT of one 128×128 scale (step 4, bin 8, fast), ms per image: ours (batched) and VLFeat's;
  * the whole multi-scale descriptor (the MDI pipeline's nine scales with resizing and smoothing), images/s;
  * SIFT + PCA + VLAD assignment and aggregation (k = 1024), images/s;
  * top-1 retrieval agreement between DenseVLAD on our dense SIFT and on VLFeat's, skimage photographs as the
    reference and shifted, noisy copies as queries.

Usage: python benchmarks/place_descriptors.py [--threads 1] [--batch 16] [--repeats 3]
VLFeat is single-threaded; --threads 1 (the default) is the like-for-like comparison.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from domadapt_place.descriptors.base import DescriptorEnv, TensorStream
from domadapt_place.descriptors.kmeans import prepare_images
from domadapt_place.descriptors.vlad import DenseVLAD
from domadapt_place.dsift import DenseSIFT, DenseSIFTFeatures, _apply_separable, dense_sift, frame_grid

try:
    from cyvlfeat.sift import dsift as vl_dsift
except ImportError:  # pragma: no cover - optional reference
    vl_dsift = None


def _time(fn, repeats: int) -> float:
    fn()  # warm-up (allocations, caches)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


class VLFeatSIFT(DenseSIFT):
    """The same multi-scale pipeline with VLFeat's dsift at each scale (resizing and smoothing shared)."""

    def __call__(self, images: torch.Tensor) -> DenseSIFTFeatures:
        cfg = self.config
        h, w = images.shape[-2:]
        per_image, frames = [], []
        for img in images:
            descs = []
            for scale in cfg.scales:
                rows, cols = self._scale_matrix(h, scale), self._scale_matrix(w, scale)
                if frame_grid(rows.shape[0], cols.shape[0], cfg.step, cfg.bin)[0] == 0:
                    continue
                im = _apply_separable(img[None].float(), rows, cols)[0, 0].numpy()
                f, d = vl_dsift(np.ascontiguousarray(im), step=cfg.step, size=cfg.bin, fast=cfg.fast,
                                float_descriptors=True)
                descs.append(d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12))
                if len(per_image) == 0:
                    frames.append(np.c_[f[:, 1], f[:, 0], np.full(len(f), cfg.bin)] / scale)
            per_image.append(np.concatenate(descs))
        d = torch.from_numpy(np.stack(per_image)).float()
        return DenseSIFTFeatures(d, torch.from_numpy(np.concatenate(frames)).float(), d.new_zeros(d.shape[:2]))


def _photographs() -> torch.Tensor:
    from skimage import data
    names = ["astronaut", "coffee", "chelsea", "rocket", "camera", "cat", "immunohistochemistry", "retina",
             "hubble_deep_field", "skin", "brick", "grass", "gravel", "text", "page", "moon", "coins", "horse",
             "clock", "eagle"]
    images = []
    for name in names:
        try:
            im = np.asarray(getattr(data, name)(), dtype=np.float32)
        except Exception:  # some need pooch downloads: skip those offline
            continue
        im = im / max(1.0, float(im.max()))
        t = torch.from_numpy(im)
        t = t[None] if t.dim() == 2 else t.permute(2, 0, 1)[:3]
        images.append(torch.nn.functional.interpolate(t[None].mean(1, keepdim=True), size=(160, 160),
                                                      mode="area")[0])
    return torch.stack(images)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch {args.batch}, fp32, CPU")
    torch.manual_seed(0)
    batch = torch.rand(args.batch, 1, 128, 128)
    if vl_dsift is None:
        print("cyvlfeat not importable: VLFeat columns skipped (apt-get install libvlfeat-dev; pip install cyvlfeat)")

    # 1. one scale
    ours = _time(lambda: dense_sift(batch, 4, 8), args.repeats) / args.batch * 1e3
    line = f"dense SIFT, one 128x128 scale, step 4 bin 8 fast: ours {ours:.3f} ms/image"
    if vl_dsift is not None:
        im = batch[0, 0].numpy().copy()
        vl = _time(lambda: [vl_dsift(im, step=4, size=8, fast=True, float_descriptors=True) for _ in range(10)],
                   args.repeats) / 10 * 1e3
        line += f" | VLFeat {vl:.3f} ms/image | ratio {vl / ours:.2f}x"
    print(line)

    # 2. whole multi-scale descriptor
    sift = DenseSIFT()
    k_total = sift(batch[:1]).descriptors.shape[1]
    ours = args.batch / _time(lambda: sift(batch), args.repeats)
    line = f"multi-scale dense SIFT (9 scales, resize + smooth, {k_total} descr/image): ours {ours:.1f} images/s"
    if vl_dsift is not None:
        vls = VLFeatSIFT()
        n_vl = min(args.batch, 8)
        vl = n_vl / _time(lambda: vls(batch[:n_vl]), args.repeats)
        line += f" | VLFeat {vl:.1f} images/s | ratio {ours / vl:.2f}x"
    print(line)

    # 3. SIFT + PCA + VLAD with k = 1024 (vocabulary from a small sample: timing, not quality)
    photos = _photographs()
    cfg = DenseVLAD.Config(k=1024, max_train_descriptors=40_000, kmeans_iterations=4)
    vlad = DenseVLAD(cfg)
    vlad.fit(TensorStream(photos, args.batch), np.zeros((len(photos), 2)), DescriptorEnv(seed=0))
    stream = TensorStream(batch.repeat(1, 3, 1, 1), args.batch)
    rate = args.batch / _time(lambda: vlad.compute(stream, DescriptorEnv()), args.repeats)
    print(f"DenseVLAD k=1024, PCA 100 + xy (SIFT + assignment + aggregation): {rate:.1f} images/s")

    # 4. retrieval agreement, our dense SIFT vs VLFeat's, same vocabulary-learning recipe
    if vl_dsift is None:
        return
    g = torch.Generator().manual_seed(1)
    shifts = [(3, 5), (-4, 2), (6, -6)]
    reference = photos[:, :, 16:144, 16:144]
    queries = torch.cat([photos[:, :, 16 + dy:144 + dy, 16 + dx:144 + dx] for dy, dx in shifts])
    queries = (queries + 0.03 * torch.randn(queries.shape, generator=g)).clamp(0, 1)
    truth = np.tile(np.arange(len(photos)), len(shifts))
    top1 = {}
    for name, extractor in (("ours", None), ("vlfeat", VLFeatSIFT())):
        d = DenseVLAD(DenseVLAD.Config(k=64, max_train_descriptors=40_000, kmeans_iterations=10))
        if extractor is not None:
            d._sift = extractor
        d.fit(TensorStream(reference, 8), np.zeros((len(reference), 2)), DescriptorEnv(seed=0))
        r = d.compute(TensorStream(reference, 8), DescriptorEnv())
        q = d.compute(TensorStream(queries, 8), DescriptorEnv())
        top1[name] = np.argmax(q @ r.T, axis=1)
    agree = np.mean(top1["ours"] == top1["vlfeat"])
    print(f"retrieval, {len(reference)} skimage photographs, {len(queries)} shifted noisy queries, DenseVLAD k=64: "
          f"recall@1 ours {np.mean(top1['ours'] == truth):.3f}, VLFeat {np.mean(top1['vlfeat'] == truth):.3f}, "
          f"top-1 agreement {agree:.3f}")
    a = prepare_images(reference[:4], 128)
    ds = DenseSIFT()(a).descriptors
    dv = VLFeatSIFT()(a).descriptors
    print(f"descriptor agreement (4 photographs, all scales): mean cosine {(ds * dv).sum(-1).mean():.6f}, "
          f"max |diff| {(ds - dv).abs().max():.4f}")


if __name__ == "__main__":
    main()
