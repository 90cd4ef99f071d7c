"""Headroom of the PDR on IMU logs with surveyed points: how much of the p75 error is heading, how much
step length?

    nice -n 5 taskset -c 1 .venv/bin/python benchmarks/pdr_headroom.py [--folder ../shared/data/imu/ipin2023/more]

For every log, the steps (times, Weinberg lengths) of the shipped PDR are kept and the heading is
replaced (scored like the competition: p75 of the horizontal error at the POSI points, start at
the first POSI point):

* ``no_mdr`` / ``mdr`` -- the headings of ``pdr=madgwick_no_mdr`` / the default MDR-PDR (absolute,
  declination 4.0 deg): the figures being improved;
* ``gt_heading`` -- every step takes the direction of the surveyed segment it lies in (POSI point
  i -> i+1, by time): a PDR whose heading is perfect (up to the walker's deviations from the
  straight segment) with today's steps. Its p75 is the floor heading work alone can reach;
* ``gt_heading+walk_scale`` -- the same with ONE length scale per walk, the least-squares best
  (oracle) one: what a perfect per-walk step-length calibration would add;
* ``gt_len`` -- our heading (no-MDR) with the step lengths rescaled per segment so that each
  segment's length is right: the floor step-length work alone can reach.

Ground truth is used here only to *measure* the floors; nothing is chosen on it.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from src.pdr.config import PDRConfig  # noqa: E402
from src.pdr.crossval import IPIN_DECLINATION_DEG, require_ground_truth, route_of  # noqa: E402
from src.pdr.evaluate import point_errors  # noqa: E402
from src.pdr.folder import recordings_in  # noqa: E402
from src.pdr.pipeline import run_pdr  # noqa: E402
from src.utils.runtime import cli_errors  # noqa: E402


def _segment_of(step_t: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Index i of the surveyed segment (gt[i] -> gt[i+1]) holding each step (by time); -1 outside."""
    i = np.searchsorted(gt[:, 0], step_t, side="left") - 1
    i[(i < 0) | (i >= len(gt) - 1)] = -1
    return i


def _p75(res, length, heading, gt) -> float:
    xy = np.empty((length.shape[0] + 1, 2))
    xy[0] = gt[0, 1:3]
    xy[1:] = xy[0] + np.cumsum(length[:, None] * np.c_[np.cos(heading), np.sin(heading)], axis=0)
    e = point_errors(replace(res, xy=xy), gt)
    return float(np.percentile(e, 75))


def headroom(rec, cfg_nomdr: PDRConfig, cfg_mdr: PDRConfig) -> dict[str, float]:
    """The floors of one log (the columns of the table); a one-line DataError for a log without surveyed points."""
    require_ground_truth([rec])
    gt = rec.gt_points
    r0 = run_pdr(rec, cfg_nomdr)
    r1 = run_pdr(rec, cfg_mdr)
    seg = _segment_of(r0.step_t, gt)
    d = np.diff(gt[:, 1:3], axis=0)
    seg_dir = np.arctan2(d[:, 1], d[:, 0])
    seg_len = np.hypot(d[:, 0], d[:, 1])
    h_gt = np.where(seg >= 0, seg_dir[np.maximum(seg, 0)], r0.heading)
    out = {"no_mdr": _p75(r0, r0.length, r0.heading, gt), "mdr": _p75(r1, r1.length, r1.heading, gt),
           "gt_heading": _p75(r0, r0.length, h_gt, gt)}
    # one oracle scale per walk (perfect heading): grid search of the p75 itself
    scales = np.linspace(0.7, 1.3, 61)
    out["gt_heading+walk_scale"] = min(_p75(r0, s * r0.length, h_gt, gt) for s in scales)
    # per-segment length fix with our heading
    L = r0.length.copy()
    for i in range(len(seg_len)):
        m = seg == i
        if np.any(m) and L[m].sum() > 0:
            L[m] *= seg_len[i] / L[m].sum()
    out["gt_len"] = _p75(r0, L, r0.heading, gt)
    # distance ratio over the surveyed part (PDR / surveyed polyline)
    inside = seg >= 0
    out["dist_ratio"] = float(r0.length[inside].sum() / max(seg_len[np.unique(seg[inside])].sum(), 1e-9))
    return out


@cli_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--folder", default="../shared/data/imu/ipin2023/more")
    a = ap.parse_args(argv)
    base = PDRConfig(heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG)
    nomdr = replace(base, mdr_mode="band", use_mdr=False)
    cols = ["no_mdr", "mdr", "gt_heading", "gt_heading+walk_scale", "gt_len", "dist_ratio"]
    rows = []
    recs = [rec for _, rec in recordings_in(a.folder)]
    require_ground_truth(recs)   # every log must have surveyed points: said before any row is printed
    print("| log | route | " + " | ".join(cols) + " |")
    print("|---|---|" + "---:|" * len(cols))
    for rec in recs:
        r = headroom(rec, nomdr, base)
        rows.append(r)
        print(f"| {rec.name} | {route_of(rec.name)} | " + " | ".join(f"{r[c]:.2f}" for c in cols) + " |", flush=True)
    print("| **mean** | | " + " | ".join(f"{np.mean([r[c] for r in rows]):.2f}" for c in cols) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
