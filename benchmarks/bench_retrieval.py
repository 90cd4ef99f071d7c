"""Retrieval speed figures (prints; not a test).

1. Ground-truth build time (KD-tree) on the real Pitts30k-test and Tokyo 24/7 geometry
   (``../shared/data/vpr/*_gt.npz``): evaluation positives (25 m, sorted), training positives
   (10 m) and potential positives (25 m, for negatives).
2. Exact search time at Pitts30k-test scale (6,816 x 10,000) and Tokyo 24/7 scale (315 x 75,984)
   with random 4096-D float32 descriptors: faiss IndexFlatL2 vs blocked torch vs blocked numpy,
   with the peak extra resident memory of each (sampled from /proc/self/statm).

    .venv/bin/python benchmarks/bench_retrieval.py [--threads 2] [--repeats 3] [--dim 4096]
        [--scales pitts30k tokyo247] [--backends torch faiss numpy] [--device cpu|cuda]
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

def _early_threads() -> str:
    """BLAS thread counts must be set before numpy is imported."""
    argv = sys.argv
    return argv[argv.index("--threads") + 1] if "--threads" in argv[:-1] else "2"


for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, _early_threads())

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO / ".." / "shared" / "data" / "vpr"

SCALES = {"pitts30k": (6816, 10000), "tokyo247": (315, 75984)}


class PeakRSS:
    """Peak resident memory above the value at entry (bytes), sampled every 2 ms."""

    def __init__(self) -> None:
        self.page = os.sysconf("SC_PAGE_SIZE")

    def _rss(self) -> int:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * self.page

    def __enter__(self) -> "PeakRSS":
        self.base = self.peak = self._rss()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            time.sleep(0.002)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._rss())

    @property
    def extra_mb(self) -> float:
        return (self.peak - self.base) / 2**20


def bench_ground_truth() -> None:
    from src.data.ground_truth import positives_within

    print("== ground truth (scipy cKDTree) on the real geometry ==")
    for name in ("pitts30k_test", "tokyo247"):
        f = SHARED / f"{name}_gt.npz"
        if not f.is_file():
            print(f"{name}: {f} not found, skipped")
            continue
        gt = np.load(f)
        db, q = gt["utmDb"], gt["utmQ"]
        times = {}
        t0 = time.perf_counter()
        pos = positives_within(db, q, 25.0)
        times["eval 25 m sorted"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        positives_within(db, q, 10.0)
        times["train 10 m sorted"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        positives_within(db, q, 25.0, sort=False)
        times["potential 25 m"] = time.perf_counter() - t0
        n = np.array([len(p) for p in pos])
        print(f"{name}: {len(q)} queries x {len(db)} db; positives/query within 25 m: "
              f"mean {n.mean():.1f}, min {n.min()}, max {n.max()}")
        total = sum(times.values())
        print("  " + ", ".join(f"{k}: {v:.3f} s" for k, v in times.items()) + f"  (all three: {total:.3f} s)")


def bench_search(scales, backends, dim: int, repeats: int, device: str, k: int) -> None:
    import torch

    from src.retrieval.search import exact_topk

    print(f"== exact search, {dim}-D float32 random descriptors, k={k}, threads={torch.get_num_threads()}, "
          f"device={device} ==")
    rng = np.random.default_rng(0)
    for scale in scales:
        m, n = SCALES[scale]
        q = rng.standard_normal((m, dim), dtype=np.float32)
        db = rng.standard_normal((n, dim), dtype=np.float32)
        print(f"{scale}: {m} x {n} (db {db.nbytes / 2**20:.0f} MB, queries {q.nbytes / 2**20:.0f} MB)")
        times: dict[str, list[float]] = {b: [] for b in backends}
        peak: dict[str, float] = {b: 0.0 for b in backends}
        result: dict[str, np.ndarray] = {}
        for backend in backends:  # warm-up (threads, kernels)
            exact_topk(q[:8], db[:2048], k, backend=backend, **({"device": device} if backend == "torch" else {}))
        for _ in range(repeats):  # interleaved, so that load from other processes hits all backends alike
            for backend in backends:
                kw = {"device": device} if backend == "torch" else {}
                with PeakRSS() as mem:
                    t0 = time.perf_counter()
                    _, result[backend] = exact_topk(q, db, k, backend=backend, **kw)
                    times[backend].append(time.perf_counter() - t0)
                peak[backend] = max(peak[backend], mem.extra_mb)
        ref = result[backends[0]]
        for backend in backends:
            t = np.array(times[backend])
            agree = "" if backend == backends[0] else \
                f", top-{k} agreement with {backends[0]}: {(result[backend] == ref).mean() * 100:.2f}%"
            print(f"  {backend:6s} best {t.min():7.3f} s, median {np.median(t):7.3f} s ({repeats} runs), "
                  f"peak extra RSS {peak[backend]:6.0f} MB{agree}")
        del q, db


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dim", type=int, default=4096)
    ap.add_argument("--k", type=int, default=25)
    ap.add_argument("--scales", nargs="+", default=list(SCALES), choices=list(SCALES))
    ap.add_argument("--backends", nargs="+", default=["torch", "faiss", "numpy"], choices=["torch", "faiss", "numpy"])
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--skip-gt", action="store_true")
    args = ap.parse_args()
    for key in ("threads", "repeats", "dim", "k"):
        if getattr(args, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(args, key)}")

    import faiss
    import torch

    if args.device == "cuda" and not torch.cuda.is_available():
        ap.error("--device cuda: no CUDA device is available (torch.cuda.is_available() is false)")
    torch.set_num_threads(args.threads)
    faiss.omp_set_num_threads(args.threads)
    print(f"torch {torch.__version__}, faiss {faiss.__version__}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs visible")
    if not args.skip_gt:
        bench_ground_truth()
    bench_search(args.scales, args.backends, args.dim, args.repeats, args.device, args.k)


if __name__ == "__main__":
    main()
