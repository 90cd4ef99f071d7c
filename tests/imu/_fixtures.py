"""Writers of tiny recordings in the exact on-disk formats the readers accept."""
from __future__ import annotations

from pathlib import Path

import numpy as np

IPIN_HEADER = """% LogFile created by the 'GetSensorData' App for Android.
% Date of creation: Wed Jun 14 10:00:58 GMT+02:00 2023
%
% LogFile Data format:
% Accelerometer data: \t'ACCE;AppTimestamp(s);SensorTimestamp(s);Acc_X(m/s^2);Acc_Y(m/s^2);Acc_Z(m/s^2);Accuracy(integer)'
% Gyroscope data:     \t'GYRO;AppTimestamp(s);SensorTimestamp(s);Gyr_X(rad/s);Gyr_Y(rad/s);Gyr_Z(rad/s);Accuracy(integer)'
% Magnetometer data:  \t'MAGN;AppTimestamp(s);SensorTimestamp(s);Mag_X(uT);;Mag_Y(uT);Mag_Z(uT);Accuracy(integer)'
% Orientation data:   \t'AHRS;AppTimestamp(s);SensorTimestamp(s);PitchX(deg);RollY(deg);YawZ(deg);Quat(2);Quat(3);Quat(4);Accuracy(int)'
% POSI Reference:    \t\t'POSI;Timestamp(s);Counter;Latitude(degrees); Longitude(degrees);floor ID(0,1,2..4);Building ID(0,1,2..3);'
%
% Note that there are two timestamps:
%  -'AppTimestamp' is set by the Android App as data is read.
%  -'SensorTimestamp' is set by the sensor itself.
"""


def smooth_signals(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deterministic smooth acc (m/s^2), gyr (rad/s), mag (uT) at times ``t``."""
    acc = np.column_stack([0.3 * np.sin(2 * np.pi * 0.7 * t), 0.2 * np.cos(2 * np.pi * 0.5 * t),
                           9.81 + 1.5 * np.sin(2 * np.pi * 1.8 * t)])
    gyr = np.column_stack([0.05 * np.sin(t), 0.04 * np.cos(t), 0.3 + 0.1 * np.sin(0.5 * t)])
    mag = np.column_stack([20 + np.sin(t), 2 * np.cos(t), -42 + 0.5 * np.sin(0.3 * t)])
    return acc, gyr, mag


def write_ipin(path: Path, duration: float = 6.0, offset: float = -65093.5, app_jitter: float = 0.004,
               posi: list[tuple[float, float, float]] | None = None, rate: dict[str, float] | None = None,
               mutate=None) -> Path:
    """A GetSensorData logfile: ACCE/MAGN at 50 Hz, GYRO at 100 Hz, AHRS and POSI lines.

    SensorTimestamp = AppTimestamp - offset - latency; ``mutate(kind, rows)`` may edit rows.
    """
    rate = rate or {"ACCE": 50.0, "GYRO": 100.0, "MAGN": 50.0}
    rng = np.random.default_rng(1)
    lines: list[tuple[float, str]] = []
    for kind, fs in rate.items():
        ts = np.arange(0.05, duration, 1.0 / fs)
        acc, gyr, mag = smooth_signals(ts)
        vals = {"ACCE": acc, "GYRO": gyr, "MAGN": mag}[kind]
        app = ts + rng.uniform(0.0005, app_jitter, ts.shape)
        rows = [[a, s - offset, *v, 3] for a, s, v in zip(app, ts, vals)]
        if mutate is not None:
            rows = mutate(kind, rows)
        for a, s, x, y, z, acc_ in rows:
            lines.append((a, f"{kind};{a:.4f};{s:.4f};{x:.5f};{y:.5f};{z:.5f};{acc_}"))
    for i, (tp, lat, lon) in enumerate(posi or []):
        lines.append((tp, f"POSI;{tp:.4f};{i + 1};{lat:.12f};{lon:.12f};0;100"))
    lines.append((0.07, "SOUN;0.0676;3093.40;0.09441;73.48"))
    lines.append((0.09, "AHRS;0.0547;65093.5471;49.975651;11.576796;-16.530445;0.42904782;0.03004867;-0.08747417;3"))
    lines.sort(key=lambda x: x[0])
    path.write_text(IPIN_HEADER + "\n".join(l for _, l in lines) + "\n")
    return path


def write_phyphox(folder: Path, duration: float = 5.0, fs: float = 100.7, sensors=("acc", "gyr", "mag"),
                  acc_unit: str = "m/s^2") -> Path:
    """A phyphox export folder (quoted headers, scientific notation, time column first)."""
    folder.mkdir(parents=True, exist_ok=True)
    t = 0.0034 + np.arange(0, duration, 1.0 / fs)
    acc, gyr, mag = smooth_signals(t)
    if acc_unit == "g":
        acc = acc / 9.80665
    spec = {"acc": ("Accelerometer.csv", acc, acc_unit), "gyr": ("Gyroscope.csv", gyr, "rad/s"),
            "mag": ("Magnetometer.csv", mag, "µT")}
    for s in sensors:
        fname, v, unit = spec[s]
        hdr = '"Time (s)","X ({u})","Y ({u})","Z ({u})"'.format(u=unit)
        rows = "\n".join(f"{a:.9E},{x:.9E},{y:.9E},{z:.9E}" for a, (x, y, z) in zip(t, v))
        (folder / fname).write_text(hdr + "\n" + rows + "\n", encoding="utf-8")
    return folder


def write_oxford(path: Path, duration: float = 5.0, gt_steps: int = 9, zero_first: bool = True) -> Path:
    """Oxford step-counter CSV: ns timestamps, acc xyz, alg/gt/hw step counts, no header."""
    t = np.arange(0, duration, 0.01)
    acc, _, _ = smooth_signals(t)
    ns = (1012461540465 + t * 1e9).astype(np.int64)
    gt = np.minimum(gt_steps, (t / duration * (gt_steps + 1)).astype(int))
    gt[-1] = gt_steps
    lines = []
    for i in range(len(t)):
        a = (0.0, 0.0, 0.0) if (zero_first and i == 0) else acc[i]
        lines.append(f"{ns[i]},{a[0]:.7f},{a[1]:.7f},{a[2]:.7f},{max(0, gt[i] - 1)},{gt[i]},0")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_xio(path: Path, duration: float = 5.0) -> Path:
    """x-io Fusion sensor_data.csv: time s, gyro deg/s, acc g, mag uT."""
    t = np.arange(0, duration, 0.01)
    acc, gyr, mag = smooth_signals(t)
    hdr = ("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
           "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)")
    rows = [hdr] + [",".join(f"{v:.8g}" for v in (ti, *np.degrees(g), *(a / 9.80665), *m))
                    for ti, g, a, m in zip(t, gyr, acc, mag)]
    path.write_text("\n".join(rows) + "\n")
    return path
