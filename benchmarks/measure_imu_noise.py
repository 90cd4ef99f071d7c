"""Sensor noise levels of the real phone recordings, measured on their stationary segments.

Run once (``.venv/bin/python benchmarks/measure_imu_noise.py [--data ../shared/data/imu]``); the
numbers it prints are copied into ``conf/walk/*.yaml`` (comments name this script and the files), so
the simulated walk never reads ``../shared`` at run time.

The stationary segments are the quietest 1-s windows (``segments()``): the recording is cut into
consecutive 1-s windows, those whose mean gyroscope norm is below 0.1 rad/s are kept, and of these
the 10 % (rounded up) with the lowest spread (std) of |acc| -- a hand-held phone is never
perfectly still, so these are the windows where sensor noise, not hand tremor, dominates. On each
window the per-axis standard deviation after removing a linear trend is the white noise at 100 Hz
(the rate the readers resample to); the printed figures are the medians over the windows. The
per-axis gyro mean of a window is the turn-on bias; the spread of the window means of one
recording gives the bias drift.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from src.imu.loader import load_recording  # noqa: E402

FILES = ["ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt",
         "ipin2023/more/IPIN2023_T3_TrainingTrial02_repetition01.txt.xz",
         "ipin2023/more/IPIN2023_T3_TrainingTrial03_repetition01.txt.xz",
         "ipin2023/more/IPIN2023_T3_TrainingTrial22_repetition01.txt.xz",
         "aymdi-loop", "xio-fusion/sensor_data.csv"]


def segments(rec, win_s: float = 1.0, quiet: float = 0.1):
    """The quietest 1-s windows: mean gyro norm < 0.1 rad/s, then the ``quiet`` share with the
    lowest acceleration spread (a hand-held phone is never perfectly still; this keeps the
    windows where sensor noise, not hand tremor, dominates)."""
    n = int(win_s * rec.fs)
    g = np.linalg.norm(rec.gyr, axis=1)
    a = np.linalg.norm(rec.acc, axis=1)
    wins = [(s, s + n) for s in range(0, rec.n - n, n) if g[s:s + n].mean() < 0.1]
    if not wins:
        return []
    spread = np.array([a[s:e].std() for s, e in wins])
    keep = np.argsort(spread)[: max(1, int(np.ceil(quiet * len(wins))))]
    return [wins[i] for i in sorted(keep)]


def detrended_std(x: np.ndarray) -> np.ndarray:
    t = np.arange(len(x))
    return np.array([np.std(x[:, j] - np.polyval(np.polyfit(t, x[:, j], 1), t)) for j in range(x.shape[1])])


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "imu",
                    help="folder holding the recordings (default: %(default)s); files: " + ", ".join(FILES))
    base = ap.parse_args(argv).data
    for f in FILES:
        p = base / f
        if not p.exists():
            print(f"{f}: absent")
            continue
        rec = load_recording(p)  # .xz recordings are read as they are (the readers decompress)
        segs = segments(rec)
        if not segs:
            print(f"{f}: no stationary segment")
            continue
        acc = np.array([detrended_std(rec.acc[a:b]) for a, b in segs])
        gyr = np.array([detrended_std(rec.gyr[a:b]) for a, b in segs])
        mag = np.array([detrended_std(rec.mag[a:b]) for a, b in segs]) if rec.mag is not None else None
        gstd = [rec.gyr[a:b].mean(0) for a, b in segs]
        bias = np.array([rec.gyr[a:b].mean(0) for a, b in segs])
        field = np.array([np.linalg.norm(rec.mag[a:b], axis=1).mean() for a, b in segs]) if rec.mag is not None else []
        dur = sum((b - a) for a, b in segs) / rec.fs
        print(f"{f}: fs={rec.fs:g} Hz, {len(segs)} quiet 1-s windows ({dur:.0f} s)")
        print(f"  acc std (m/s^2) per axis median: {np.median(acc, 0).round(4)}")
        print(f"  gyr std (rad/s) per axis median: {np.median(gyr, 0).round(5)}")
        if mag is not None:
            print(f"  mag std (uT)    per axis median: {np.median(mag, 0).round(3)}; |B| {np.round(field, 1)}")
        print(f"  gyr mean (rad/s) over quiet windows: median {np.median(bias, 0).round(4)}, "
              f"spread (std over windows) {np.std(bias, 0).round(4)}")


if __name__ == "__main__":
    main()
