"""StreamingPDR review 7: keep_samples' per-sample heading is the batch heading (it was uninitialised memory),
and a units refusal says what to do with the pushed samples (it named acc_unit=, which StreamingPDR refuses)."""
from __future__ import annotations

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk(duration_s=30.0, yaw_rate=0.05, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.3}, seed=5)


def _stream(walk, cfg, chunk, **kw):
    sp = StreamingPDR(cfg, walk.fs, keep_samples=True, **kw)
    for a in range(0, walk.n, chunk):
        sp.push(walk.t[a:a + chunk], walk.acc[a:a + chunk], walk.gyr[a:a + chunk], walk.mag[a:a + chunk])
    sp.finish()
    return sp, {k: np.concatenate([d[k] for d in sp.samples]) for k in sp.samples[0]}


@pytest.mark.parametrize("mode", ["absolute", "initial"])
@pytest.mark.parametrize("chunk", [1, 97, 100_000])
def test_kept_heading_equals_batch_heading_samples(walk, mode, chunk):
    cfg = PDRConfig(heading_mode=mode)
    b = run_pdr(walk, cfg)
    sp, cat = _stream(walk, cfg, chunk, start_t=b.start_t)
    assert cat["heading"].shape == (walk.n,)
    np.testing.assert_array_equal(cat["heading"], b.heading_samples)


def test_kept_heading_is_nan_until_the_offset_is_known(walk):
    """initial mode: the offset is fixed at the first step; the samples kept before it are NaN, then filled."""
    cfg = PDRConfig(heading_mode="initial")
    sp = StreamingPDR(cfg, walk.fs, keep_samples=True, reference=run_pdr(walk, cfg).mdr_reference)
    sp.push(walk.t[:20], walk.acc[:20], walk.gyr[:20], walk.mag[:20])   # 0.2 s: no step yet
    assert sp.heading_offset is None and len(sp.samples) == 1 and np.all(np.isnan(sp.samples[0]["heading"]))
    k = 20
    while sp.heading_offset is None:
        sp.push(walk.t[k:k + 10], walk.acc[k:k + 10], walk.gyr[k:k + 10], walk.mag[k:k + 10])
        k += 10
    h = np.concatenate([d["heading"] for d in sp.samples])
    raw = np.concatenate([d["psi_raw"] for d in sp.samples])
    assert np.all(np.isfinite(h))
    np.testing.assert_allclose(np.angle(np.exp(1j * (h - raw - sp.heading_offset))), 0.0, atol=1e-12)


@pytest.mark.parametrize("sensor, scale, unit, factor", [("acc", 1 / 9.80665, "g", "9.80665"),
                                                         ("gyr", 180 / np.pi, "deg/s", "0.0174533"),
                                                         ("mag", 1000.0, "nT", "0.001")])
def test_units_refusal_says_what_to_do_with_the_samples(walk, sensor, scale, unit, factor):
    """Before: 'pass acc_unit='g' to convert', a loader option: StreamingPDR(acc_unit=...) is a TypeError."""
    x = {"acc": walk.acc, "gyr": walk.gyr, "mag": walk.mag}
    x[sensor] = x[sensor] * scale
    if sensor == "gyr":   # a turning phone, so that its rate in deg/s is seen
        x[sensor] = x[sensor] + np.array([0.0, 0.0, 90.0])
    sp = StreamingPDR(PDRConfig(), walk.fs)
    with pytest.raises(ValueError) as e:
        sp.push(walk.t[:200], x["acc"][:200], x["gyr"][:200], x["mag"][:200])
    msg = str(e.value)
    assert "\n" not in msg and "_unit=" not in msg
    assert f"multiply the {dict(acc='accelerometer', gyr='gyroscope', mag='magnetometer')[sensor]} samples by " \
           f"{factor} to convert {unit} to" in msg and msg.endswith("start a new StreamingPDR")
