"""Madgwick filter: agreement with ahrs' Madgwick, constant yaw rate, heading conventions."""
from __future__ import annotations

import numpy as np
import pytest

from src.imu.recording import Recording
from benchmarks.pdr_compare import ahrs_madgwick, angle_diff_deg
from src.pdr.config import PDRConfig
from src.pdr.madgwick import ecompass_quaternion, forward_heading, madgwick_filter, quat_to_matrix
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import device_rotation, synthetic_walk


def _tumbling(n=1500, fs=100.0, seed=3):
    """Undisturbed field, a device tumbling about all axes (integrated exactly), noisy sensors."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    w = np.column_stack([0.8 * np.sin(1.3 * t), 0.6 * np.cos(0.7 * t), 0.5 + 0.4 * np.sin(0.4 * t)])
    r = np.empty((n, 3, 3))
    r[0] = device_rotation(np.array(0.3))
    for k in range(1, n):  # exact rotation with constant rate over each interval
        th = w[k] / fs
        a = np.linalg.norm(th)
        kx = np.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]]) / a
        r[k] = r[k - 1] @ (np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx)
    b = np.array([48 * np.cos(np.radians(65)), 0, -48 * np.sin(np.radians(65))])
    acc = np.einsum("nji,j->ni", r, [0, 0, 9.80665]) + rng.normal(0, 0.05, (n, 3))
    mag = np.einsum("nji,j->ni", r, b) + rng.normal(0, 0.3, (n, 3))
    gyr = np.vstack([w[1:], w[-1:]]) + rng.normal(0, 0.003, (n, 3))  # rate over the next interval
    return Recording(t=t, fs=fs, acc=acc, gyr=gyr, mag=mag), r


def test_madgwick_agrees_with_ahrs_on_undisturbed_data():
    rec, r_true = _tumbling()
    q0 = ecompass_quaternion(rec.acc[0], rec.mag[0])
    for beta in (0.041, 0.1):
        ours = madgwick_filter(rec.gyr, rec.acc, rec.mag, rec.fs, beta=beta, q0=q0)
        ref = ahrs_madgwick(rec, beta=beta, q0=q0)
        # angle between the two orientations
        dot = np.clip(np.abs(np.sum(ours * ref, axis=1)), 0, 1)
        ang = np.degrees(2 * np.arccos(dot))
        assert ang.max() < 1.0, ang.max()
        # and both track the true orientation
        r = quat_to_matrix(ours)
        err = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", r, r_true) - 1) / 2, -1, 1)))
        assert np.median(err[300:]) < 3.0


def test_imu_mode_has_no_yaw_correction():
    rec, _ = _tumbling(n=600)
    q0 = ecompass_quaternion(rec.acc[0], rec.mag[0])
    with_mag = madgwick_filter(rec.gyr, rec.acc, rec.mag, rec.fs, beta=0.1, q0=q0, alpha=1.0)
    no_mag = madgwick_filter(rec.gyr, rec.acc, rec.mag, rec.fs, beta=0.1, q0=q0, alpha=0.0)
    no_mag2 = madgwick_filter(rec.gyr, rec.acc, None, rec.fs, beta=0.1, q0=q0)
    assert np.allclose(no_mag, no_mag2)
    assert not np.allclose(with_mag, no_mag)


def test_constant_yaw_rate_gives_heading():
    rate = np.radians(20.0)
    rec = synthetic_walk(duration_s=30.0, psi0=1.0, yaw_rate=rate, noise={"acc": 0.05, "gyr": 0.003, "mag": 0.3})
    truth = rec.meta["psi_true"]
    res = run_pdr(rec, PDRConfig(heading_mode="absolute"))
    err = angle_diff_deg(res.heading_samples, truth)
    assert np.abs(err[200:]).max() < 2.0 and abs(np.mean(err[200:])) < 0.5
    # step headings: circular mean over the step ~ truth at the middle of the step interval
    # (after the first, whose segment is shorter; steps are 0.8 s apart)
    mid = truth[res.step_idx] - rate * 0.4
    assert np.abs(angle_diff_deg(res.heading[1:], mid[1:])).max() < 2.0
    # gyro only (no magnetometer), aligned on the first step: integrates the rate exactly
    g = Recording(t=rec.t, fs=rec.fs, acc=rec.acc, gyr=rec.gyr)
    res_g = run_pdr(g, PDRConfig(heading_mode="initial", initial_heading=0.0))
    d = np.unwrap(res_g.heading_samples)
    slope = np.polyfit(rec.t[200:], d[200:], 1)[0]
    assert slope == pytest.approx(rate, rel=2e-3)
    assert res_g.heading[0] == pytest.approx(0.0, abs=1e-12)


def test_gyro_only_heading_variance_grows_in_every_mdr_mode():
    """Without a magnetometer the heading coasts on the gyro, so its variance must grow; the Kalman
    offset filter (the default ``mdr_mode``) had reported the untouched offset variance, 0, at every step."""
    rec = synthetic_walk(duration_s=60.0, psi0=1.0, yaw_rate=0.0, noise={"acc": 0.05, "gyr": 0.003, "mag": 0.3})
    g = Recording(t=rec.t, fs=rec.fs, acc=rec.acc, gyr=rec.gyr)
    var = {}
    for mode in ("kf", "band"):
        res = run_pdr(g, PDRConfig(mdr_mode=mode, heading_mode="initial", initial_heading=0.0,
                                   heading_std_floor_deg=0.0))
        assert res.heading_var[0] > 0 and res.heading_var[-1] > 10 * res.heading_var[0], mode
        var[mode] = res.heading_var
    # the gyro's drift model is the same whichever filter would have used the field
    np.testing.assert_allclose(var["kf"], var["band"], rtol=1e-6)


def test_heading_convention_and_declination():
    # walking north (psi = pi/2) -> y grows; east (psi = 0) -> x grows
    for psi0, axis in [(np.pi / 2, 1), (0.0, 0), (np.pi, 0)]:
        rec = synthetic_walk(duration_s=10.0, psi0=psi0)
        res = run_pdr(rec, PDRConfig())
        d = res.xy[-1] - res.xy[0]
        assert abs(d[axis]) == pytest.approx(res.distance, rel=1e-3)
        assert np.sign(d[axis]) == (1 if psi0 < 3 else -1)
    # compass azimuth a -> psi = pi/2 - a; true = magnetic + declination (east positive)
    rec = synthetic_walk(duration_s=10.0, psi0=np.pi / 2)  # magnetic north
    res = run_pdr(rec, PDRConfig(declination_deg=10.0))
    assert np.allclose(res.heading, np.pi / 2 - np.radians(10.0), atol=1e-3)
    assert res.heading_offset == pytest.approx(-np.radians(10.0))
    # forward_heading of the e-compass quaternion is the true magnetic heading
    q = ecompass_quaternion(rec.acc[0], rec.mag[0])
    assert forward_heading(q) == pytest.approx(np.pi / 2, abs=1e-9)


def test_gt_segment_alignment():
    rec = synthetic_walk(duration_s=20.0, psi0=0.0)
    gt = np.array([[0.5, 0.0, 0.0], [10.0, 0.0, 8.0], [19.0, -5.0, 8.0]])  # first segment due north
    rec.gt_points = gt
    res = run_pdr(rec, PDRConfig(heading_mode="gt_segment"))
    assert res.start_t == 0.5 and np.allclose(res.xy[0], 0.0)
    assert np.allclose(res.heading, np.pi / 2, atol=1e-3)
    assert res.heading_offset == pytest.approx(np.pi / 2, abs=1e-3)
