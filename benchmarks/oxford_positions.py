"""Step counting across carrying positions: our step detector on the Oxford step counter's
``optimisation`` traces (Brajdic & Harle's successors' public set: 48 walks, 7 carrying positions,
3 phones, 4 walkers, foot-sensor ground truth).

    .venv/bin/python benchmarks/oxford_positions.py --root <Oxford-step-counter/DataSet>/optimisation [--pdr default]

Layout read: ``<root>/stats.csv`` (``#dir, user, phone, position, surface, duration(s), steps``) and
``<root>/data/<dir>/accelerometer.csv`` (no header: ``timestamp_ns, accuracy, ax, ay, az`` in m/s^2,
the phone's own rate: about 200-400 Hz), resampled to 100 Hz like every other reader. Prints the
per-trace counts and, per position, the mean signed and mean absolute count error (%).

The parameters were never chosen on these traces (they were chosen on the two Oxford *validation*
traces in ``../shared/data/imu/oxford-stepcounter``, the IPIN step regularity and the simulated
walks: see ``PDRConfig``); this is a held-out report. The validation folder's other traces are not
read here.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

LAYOUT = dict(t=0, acc=(2, 3, 4), time_unit="ns", header=False, delimiter=",")


def read_stats(path: Path) -> list[tuple[str, str, int]]:
    """``[(dir, position, gt steps)]`` from ``stats.csv`` (position lower-cased: ArmBand = Armband)."""
    out = []
    with open(path, newline="") as f:
        for i, row in enumerate(csv.reader(f)):
            if not row or row[0].lstrip().startswith("#"):
                continue
            if len(row) < 7:
                raise ValueError(f"{path}: line {i + 1}: expected 7 columns (dir, user, phone, position, surface, "
                                 f"duration, steps), got {len(row)}")
            try:
                steps = int(row[6].strip())
            except ValueError:
                raise ValueError(f"{path}: line {i + 1}: steps {row[6].strip()!r} is not a whole number") from None
            if steps <= 0:  # the count error is a percentage of it
                raise ValueError(f"{path}: line {i + 1}: steps must be > 0, got {steps}")
            out.append((row[0].strip(), row[3].strip().lower(), steps))
    if not out:
        raise ValueError(f"{path}: no traces listed")
    return out


def count_errors(root: Path, cfg) -> list[dict]:
    """One row per trace of ``stats.csv`` whose accelerometer file exists: counts and error (%)."""
    from src.imu.csvfile import CsvLayout, read_csv
    from src.pdr.pipeline import run_pdr

    rows = []
    for name, pos, gt in read_stats(root / "stats.csv"):
        f = root / "data" / name / "accelerometer.csv"
        if not f.is_file():
            continue
        rec = read_csv(f, CsvLayout(**LAYOUT), fs=100.0, required=("acc",))
        n = run_pdr(rec, cfg).n_steps
        rows.append({"trace": name, "position": pos, "gt": gt, "ours": n, "error_pct": 100.0 * (n - gt) / gt})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True, help="the Oxford DataSet's optimisation/ folder")
    ap.add_argument("--pdr", default="default", help="a conf/pdr/ preset")
    a = ap.parse_args(argv)
    from src.pdr.config import PDRConfig

    root = Path(a.root)
    if not (root / "stats.csv").is_file():
        print(f"error: {root}: no stats.csv (give the Oxford DataSet's optimisation/ folder)", file=sys.stderr)
        return 2
    try:
        cfg = PDRConfig.preset(a.pdr, heading_mode="initial")
        rows = count_errors(root, cfg)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: {root}: none of the traces in stats.csv has data/<dir>/accelerometer.csv", file=sys.stderr)
        return 2
    print("| trace | position | ground truth | ours | error (%) |\n|---|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['trace']} | {r['position']} | {r['gt']} | {r['ours']} | {r['error_pct']:+.1f} |")
    per: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        per[r["position"]].append(r["error_pct"])
    print("\n| position | traces | mean error (%) | mean abs. error (%) |\n|---|---:|---:|---:|")
    for p, v in sorted(per.items()):
        print(f"| {p} | {len(v)} | {np.mean(v):+.1f} | {np.mean(np.abs(v)):.1f} |")
    allv = np.array([r["error_pct"] for r in rows])
    print(f"| **all** | {allv.size} | {allv.mean():+.1f} | {np.abs(allv).mean():.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
