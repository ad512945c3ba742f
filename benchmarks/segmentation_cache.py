"""Peak memory of a segmentation protocol's training inputs, held in memory against the disk cache.

Builds one protocol's training set (`task.cache: memory` or `disk`) from generated driving scenes at a size of
your choosing, then reads it as the heads do (every image once, the order shuffled), in a fresh process per mode,
and prints the process's peak resident memory, the inputs' size and the time. Prints numbers; asserts nothing.

    python benchmarks/segmentation_cache.py                              # 784 scenes of 480 x 640 (MFNet's train split)
    python benchmarks/segmentation_cache.py --scenes 240 --size 96 128   # the embedded default's
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from domadapt.hardware import cpu_summary


def _status_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


class _Peaks:
    """Samples the process's anonymous and file-backed resident memory every 5 ms (Linux), keeping the peaks."""

    def __init__(self):
        import threading

        self.anon = self.file = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.anon = max(self.anon, _status_kb("RssAnon"))
            self.file = max(self.file, _status_kb("RssFile"))
            self._stop.wait(0.005)

    def stop(self):
        self._stop.set()
        self._thread.join()


def one(mode: str, scenes: int, size: list[int], run_dir: str) -> dict:
    """In this process: the protocol's training set in ``mode``, then one pass over it as a head reads it."""
    import torch

    from domadapt.plugin import TaskEnv
    from domadapt_segmentation.inputs import training_set
    from domadapt_segmentation.synthetic import SyntheticDrivingDataset
    from domadapt_segmentation.task import SegmentationTask

    config = SyntheticDrivingDataset.Config(modality="thermal", size=size, train=scenes, version="v4")
    target = SyntheticDrivingDataset(config)
    env = TaskEnv(method=None, method_name="passthrough", source=target, target=target, image_size=None,
                  channels=3, device=torch.device("cpu"), run_dir=Path(run_dir), batch_size=16)
    cfg = SegmentationTask.Config(cache=mode, encode_batch=16)
    base_anon = _status_kb("RssAnon")
    peaks = _Peaks()
    t0 = time.perf_counter()
    data = training_set(cfg, env, "target_only")
    built = time.perf_counter() - t0
    t1 = time.perf_counter()
    total = 0.0
    for i in torch.randperm(data.x.shape[0]).tolist():
        total += float(data.x[i].float().mean()) + float(data.y[i].float().mean())
    read = time.perf_counter() - t1
    peaks.stop()
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"mode": mode, "inputs_gib": data.nbytes / 2 ** 30, "peak_rss_mb": peak_mb,
            "anon_mb": (peaks.anon - base_anon) / 1024, "file_mb": peaks.file / 1024, "build_s": built,
            "read_s": read, "checksum": total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=784)
    ap.add_argument("--size", type=int, nargs=2, default=[480, 640], metavar=("H", "W"))
    ap.add_argument("--one", choices=["memory", "disk"], help=argparse.SUPPRESS)
    ap.add_argument("--run-dir", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one(a.one, a.scenes, a.size, a.run_dir)))
        return
    print(f"CPU: {cpu_summary()}; {a.scenes} thermal scenes of {a.size[0]} x {a.size[1]} as 3-channel inputs, "
          f"target only, a fresh process per mode")
    print("peak RSS: the process's (ru_maxrss, file-backed pages included); anon: the peak of its own memory above "
          "what it held before building the set; file: the peak of mapped file pages (the page cache's, evictable)")
    print(f"{'mode':<8} {'inputs GiB':>10} {'peak RSS MB':>12} {'anon MB':>8} {'file MB':>8} {'build s':>8} "
          f"{'read s':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("memory", "disk"):
            out = subprocess.run([sys.executable, __file__, "--one", mode, "--scenes", str(a.scenes), "--size",
                                  *map(str, a.size), "--run-dir", str(Path(tmp) / mode)],
                                 capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{r['mode']:<8} {r['inputs_gib']:>10.2f} {r['peak_rss_mb']:>12.0f} {r['anon_mb']:>8.0f} "
                  f"{r['file_mb']:>8.0f} {r['build_s']:>8.1f} {r['read_s']:>7.2f}")


if __name__ == "__main__":
    main()
