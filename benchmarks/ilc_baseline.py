"""The Indoor Location Competition 2.0 baseline PDR, side by side with ours, on the twelve ILC files.

    .venv/bin/python benchmarks/ilc_baseline.py [--folder ../shared/data/imu/ilc2020] [--limit N]

The baseline is the step / stride / heading PDR of the competition repository's ``compute_f.py``
(location-competition/indoor-location-competition-20, MIT), re-implemented here from its
description -- it is a reference, never part of ``src/`` -- and read from the same files:

* steps: |a| of the raw TYPE_ACCELEROMETER samples, 4th-order Butterworth low-pass at 2 Hz
  (sampling rate taken as 50 Hz, filter state warmed up on gravity), detrended by the mean of the
  last 22 filtered values; a peak / valley state machine with threshold max(0.6, 0.4 std) and a
  250 ms minimum interval; a step is counted when the signal leaves a valley;
* stride: Weinberg-like ``max(a_max - a_min, 1)^(1/4) * K`` with K from the step period and the
  |a| variance (K = 0.4 for the first step, clipped to [0.4, 0.8] then scaled by 1.0);
* heading: the phone's TYPE_ROTATION_VECTOR at the step time, azimuth ``atan2(R01, R11)`` of its
  rotation matrix; ``dx = L sin(az)``, ``dy = L cos(az)`` (floor plan taken as north-up);
* integrated from the first waypoint with NO waypoint correction (the repository's
  ``correct_positions`` snaps every segment onto the next waypoint; it uses the ground truth and is
  not a PDR).

Both are scored the same way: the position at the time of each waypoint after the start (the
first waypoint, where both tracks start, is not scored: :func:`src.pdr.evaluate.point_errors`) is
interpolated between step positions (:meth:`src.pdr.pipeline.PDRResult.position_at` semantics),
75th percentile per file, then the mean over files. Ours: default ``PDRConfig`` (parameters chosen on the IPIN logs, never on
ILC), absolute heading with declination 0 (the same north-up floor-plan assumption), and aligned on
the first waypoint segment (``gt_segment``).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from src.imu.compressed import open_text  # noqa: E402

__all__ = ["read_raw", "baseline_steps", "baseline_strides", "baseline_headings", "baseline_track", "p75_at_waypoints"]


def read_raw(path: Path) -> dict[str, np.ndarray]:
    """Raw rows (ms timestamps) of the accelerometer, rotation vector and waypoints of an ILC file."""
    acc, rot, way = [], [], []
    with open_text(path) as f:
        for line in f:
            if line.startswith("#"):
                continue
            p = line.rstrip("\n").split("\t")
            if len(p) < 4:
                continue
            if p[1] == "TYPE_ACCELEROMETER":
                acc.append([float(p[0]), float(p[2]), float(p[3]), float(p[4])])
            elif p[1] == "TYPE_ROTATION_VECTOR":
                rot.append([float(p[0]), float(p[2]), float(p[3]), float(p[4])])
            elif p[1] == "TYPE_WAYPOINT":
                way.append([float(p[0]), float(p[2]), float(p[3])])
    return {"acc": np.array(acc), "rot": np.array(rot), "way": np.array(way)}


def baseline_steps(acc: np.ndarray, fs: float = 50.0, window: int = 22, low: float = 0.6,
                   interval_ms: float = 250.0) -> tuple[np.ndarray, np.ndarray]:
    """Step times (ms) and ``[t, a_max, a_min, var]`` rows of the baseline's peak/valley detector."""
    b, a = signal.butter(4, 2.0 / (fs / 2.0), "low")
    warm = np.full(window, 9.81)
    zi = signal.lfilter_zi(b, a)
    _, zi = signal.lfilter(b, a, warm, zi=zi)
    _, zi = signal.lfilter(b, a, warm, zi=zi)
    mag = np.linalg.norm(acc[:, 1:4], axis=1)
    filt, _ = signal.lfilter(b, a, mag, zi=zi)
    win = np.zeros(window)
    marks = np.zeros(window, dtype=int)
    prev = 0.0
    state = 0
    peak = [0.0, 0.0]
    valley = [0.0, 0.0]
    times, rows = [], []
    for i in range(mag.shape[0]):
        t, v = acc[i, 0], filt[i]
        win = np.roll(win, -1)
        win[-1] = v
        mean, std = float(np.mean(win)), float(np.std(win))
        thr = max(low, 0.4 * std)
        d = v - mean
        mark = 1 if d > max(prev, thr) else (-1 if d < min(prev, -thr) else 0)
        marks = np.roll(marks, -1)
        marks[-1] = mark
        if marks[-1] == 0 and marks[-2] == 1:              # just left a peak
            if state == 0:
                peak, state = [t, v], 1
            elif state == 1 and t - peak[0] <= interval_ms and v > peak[1]:
                peak = [t, v]
            elif state == 2 and t - peak[0] > interval_ms:
                peak, state = [t, v], 1
        if marks[-1] == 0 and marks[-2] == -1:             # just left a valley
            if state == 1 and t - valley[0] > interval_ms:
                valley, state = [t, v], 2
                times.append(t)
                rows.append([t, peak[1], valley[1], std ** 2])
            elif state == 2 and t - valley[0] <= interval_ms and v < valley[1]:
                valley = [t, v]
        prev = d
    return np.array(times), np.array(rows).reshape(-1, 4)


def baseline_strides(rows: np.ndarray) -> np.ndarray:
    """Stride lengths (m): ``max(a_max - a_min, 1)^(1/4) * K_i`` with the baseline's K model."""
    k0, kmin, kmax = 0.4, 0.4, 0.8
    a0, a1, a2 = 0.21468084, 0.09154517, 0.02301998
    n = rows.shape[0]
    k = np.full(n, k0)
    periods: list[float] = []
    for i in range(n - 1):
        periods.append((rows[i + 1, 0] - rows[i, 0]) / 1000.0)
        periods = periods[-2:]
        per = sum(periods) / len(periods)
        k[i + 1] = min(max(a0 + a1 / per + a2 * rows[i, 3], kmin), kmax) * (k0 / kmin)
    return np.maximum(rows[:, 1] - rows[:, 2], 1.0) ** 0.25 * k


def baseline_headings(rot: np.ndarray, t_steps: np.ndarray) -> np.ndarray:
    """Azimuth (rad, clockwise from the plan's y axis) of the rotation vector at the step times."""
    x, y, z = rot[:, 1], rot[:, 2], rot[:, 3]
    w = np.sqrt(np.clip(1.0 - x * x - y * y - z * z, 0.0, None))
    r01 = 2 * x * y - 2 * z * w
    r11 = 1 - 2 * x * x - 2 * z * z
    az = np.arctan2(r01, r11)
    idx = np.searchsorted(rot[:, 0], t_steps)                 # same time stamps as the accelerometer
    idx = np.clip(idx, 0, len(az) - 1)
    return az[idx]


def baseline_track(raw: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Step times (s, relative to the first waypoint) and positions (S+1, 2) from the first waypoint."""
    t_steps, rows = baseline_steps(raw["acc"])
    L = baseline_strides(rows)
    az = baseline_headings(raw["rot"], t_steps)
    way = raw["way"]
    keep = t_steps >= way[0, 0]
    t_steps, L, az = t_steps[keep], L[keep], az[keep]
    # the baseline's heading h = -azimuth and step (-L sin h, L cos h) = (L sin az, L cos az)
    xy = np.vstack([way[0, 1:3], way[0, 1:3] + np.cumsum(np.column_stack([L * np.sin(az), L * np.cos(az)]), axis=0)])
    return (t_steps - way[0, 0]) / 1000.0, xy


def p75_at_waypoints(t_steps: np.ndarray, xy: np.ndarray, way_t: np.ndarray, way_xy: np.ndarray) -> float:
    """p75 of |position - waypoint| at the waypoints after the start (``way_*[1:]``; the track starts at
    waypoint 0, whose error is 0 by construction: the points :func:`src.pdr.evaluate.point_errors`
    scores), positions interpolated between steps."""
    tk = np.concatenate([[0.0], t_steps])
    way_t, way_xy = np.asarray(way_t)[1:], np.asarray(way_xy)[1:]
    p = np.column_stack([np.interp(way_t, tk, xy[:, 0]), np.interp(way_t, tk, xy[:, 1])])
    return float(np.percentile(np.hypot(*(p - way_xy).T), 75))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folder", default=str(REPO / ".." / "shared" / "data" / "imu" / "ilc2020"))
    ap.add_argument("--limit", type=int, default=0, help="only the first N files (quick runs)")
    ap.add_argument("--pdr", default="default", help="a conf/pdr/ preset for our PDR (e.g. kf_smooth)")
    a = ap.parse_args(argv)
    folder = Path(a.folder)
    files = sorted(folder.glob("*.txt*"))[: a.limit or None]
    if not files:
        print(f"(no ILC files in {folder}: skipped)")
        return 0
    from src.imu import load_recording
    from src.pdr.config import PDRConfig
    from src.pdr.evaluate import evaluate_pdr
    from src.pdr.phone import run_phone_pdr
    from src.pdr.pipeline import run_pdr

    try:  # the preset as pdr=<name> composes it (its defaults chain included)
        cfg = PDRConfig.preset(a.pdr, heading_mode="absolute", declination_deg=0.0)
    except ValueError as e:
        print(f"error: --pdr {a.pdr}: {e}", file=sys.stderr)
        return 2
    cols = [("PDR", lambda r, c: run_pdr(r, replace(c, use_mdr=False))), ("MDR-PDR", run_pdr),
            ("phone", run_phone_pdr)]
    print("| file | waypoints | baseline p75 (m) | " + " | ".join(f"{n} abs. p75 (m)" for n, _ in cols) + " | "
          + " | ".join(f"{n} 1st-seg. p75 (m)" for n, _ in cols) + " | baseline / ours steps |")
    print("|---|---:|---:|" + "---:|" * (2 * len(cols)) + "---|")
    table = []
    for f in files:
        raw = read_raw(f)
        ts, xy = baseline_track(raw)
        w = raw["way"]
        base = p75_at_waypoints(ts, xy, (w[:, 0] - w[0, 0]) / 1000.0, w[:, 1:3])
        rec = load_recording(f)
        ours = []
        for hm in ("absolute", "gt_segment"):
            for _, fn in cols:
                ours.append(evaluate_pdr(fn(rec, replace(cfg, heading_mode=hm)), rec)["p75_error_m"])
        n_ours = run_pdr(rec, cfg).n_steps
        table.append([base] + ours)
        print(f"| {rec.name} | {len(w)} | {base:.2f} | " + " | ".join(f"{v:.2f}" for v in ours)
              + f" | {len(ts)} / {n_ours} |")
    m = np.mean(table, axis=0)
    print(f"| **mean over {len(files)} files** | | {m[0]:.2f} | " + " | ".join(f"{v:.2f}" for v in m[1:]) + " | |")
    print(f"\nours (MDR-PDR, absolute) / baseline mean p75 = {m[2] / m[0]:.2f}; aligned on the first segment: "
          f"{m[5] / m[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
