"""PDRConfig rejects non-finite float options; kernel._wrap cannot loop forever; run_pdr's input warnings
(a constant magnetometer, a recording shorter than the magnetic reference window)."""
from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from src.imu.recording import Recording
from src.pdr import kernel as K
from src.pdr.config import PDRConfig
from src.pdr.pipeline import MAG_STUCK_STD_UT, run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

REPO = Path(__file__).resolve().parents[2]
FLOAT_FIELDS = [f.name for f in fields(PDRConfig) if f.type in ("float", "float | None")]


def test_every_float_field_is_covered():
    assert len(FLOAT_FIELDS) > 50 and {"declination_deg", "initial_heading", "beta_init", "init_s", "mdr_hold_s",
                                       "mdr_m_ref", "mdr_i_ref_deg", "mdr_paper_t_m", "mdr_paper_t_i_deg"} <= set(FLOAT_FIELDS)


@pytest.mark.parametrize("name", FLOAT_FIELDS)
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_float_option_is_one_line_naming_it(name, value):
    """NaN ran through to NaN positions (CLI exit 0, end_xy [null, null]); +-inf hung kernel._wrap;
    init_s / mdr_hold_s = NaN were a traceback at run time."""
    with pytest.raises(ValueError, match=rf"^PDRConfig\.{name} must be .*, got -?(nan|inf)$"):
        PDRConfig(**{name: value})


@pytest.mark.parametrize("kw, msg", [({"beta_init": -0.5}, "beta_init must be >= 0"),
                                     ({"init_s": -1.0}, "init_s must be >= 0"),
                                     ({"mdr_hold_s": -2.0}, "mdr_hold_s must be >= 0"),
                                     ({"step_length_rel_std": -0.1}, "step_length_rel_std must be >= 0"),
                                     ({"mdr_m_ref": 0.0}, "mdr_m_ref must be > 0 uT or null"),
                                     ({"mdr_i_ref_deg": 95.0}, r"mdr_i_ref_deg must be an inclination in \[-90, 90\]"),
                                     ({"declination_deg": True}, "declination_deg must be a finite number"),
                                     ({"use_mdr": "no"}, "use_mdr must be true or false"),
                                     ({"forward_axis": (math.inf, 0.0, 0.0)}, "forward_axis must be a finite non-zero")])
def test_out_of_range_option(kw, msg):
    with pytest.raises(ValueError, match=msg):
        PDRConfig(**kw)


def test_valid_optional_options_still_accepted():
    c = PDRConfig(declination_deg=-12.5, initial_heading=-1.0, beta_init=0.0, init_s=0.0, mdr_hold_s=2.0, mdr_ref="given",
                  mdr_m_ref=48.0, mdr_i_ref_deg=-60.0, mdr_paper_t_m=55.0, mdr_paper_t_i_deg=-10.0, mdr_ref_t0=3.0)
    assert c.mdr_i_ref_deg == -60.0 and replace(c, declination_deg=3).declination_deg == 3


def _wrap_by_turns(a: float) -> float:
    """The wrapping by whole turns the kernel always did (reference for bit-identity)."""
    while a > math.pi:
        a -= 2.0 * math.pi
    while a <= -math.pi:
        a += 2.0 * math.pi
    return a


def test_wrap_is_bit_identical_by_turns_within_its_range():
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-K.WRAP_STEP_MAX, K.WRAP_STEP_MAX, 20000),
                        np.arange(-15, 16) * math.pi, np.nextafter(np.arange(-15, 16) * math.pi, 0.0), [0.0, -0.0]])
    out = np.empty_like(a)
    K.offset_wrapped(a, 0.0, out)
    ref = np.array([_wrap_by_turns(float(v) + 0.0) for v in a])  # offset_wrapped wraps psi + offset
    assert out.tobytes() == ref.tobytes()


def test_wrap_of_a_huge_or_infinite_angle_returns():
    """+-inf (declination_deg=inf) or an angle too large for 2 pi to change it looped forever."""
    code = ("import math, numpy as np; from src.pdr import kernel as K; "
            "a = np.array([math.inf, -math.inf, math.nan, 1e300, -1e20, 100.0]); o = np.empty_like(a); "
            "K.offset_wrapped(a, 0.0, o); print([float(x) for x in o]); print([K._wrap.py_func(float(v)) for v in a])")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    for line in p.stdout.splitlines():
        v = np.array(eval(line, {"nan": math.nan}))
        assert np.isnan(v[:3]).all() and np.all(np.abs(v[3:]) <= math.pi)
        assert v[5] == pytest.approx(100.0 - 16 * 2 * math.pi)


def _with(rec: Recording, mag, gyr="keep") -> Recording:
    return Recording(t=rec.t, fs=rec.fs, acc=rec.acc, gyr=rec.gyr if isinstance(gyr, str) else gyr, mag=mag,
                     name=rec.name, source=rec.source)


def test_constant_magnetometer_of_a_turning_phone_warns():
    """A stuck magnetometer (aymdi-loop: 116 m loop closed 105 m open) ran without a word."""
    rec = synthetic_walk(duration_s=6.0, yaw_rate=0.3, noise={"acc": 0.05, "gyr": 0.002, "mag": 0.2})
    assert run_pdr(rec).meta["warnings"] == []
    stuck_mag = np.tile(rec.mag[0], (rec.n, 1)) + 1e-9 * np.sin(np.arange(rec.n))[:, None]
    res = run_pdr(_with(rec, stuck_mag))
    w = res.meta["warnings"]
    assert len(w) == 1 and w[0].startswith(f"{rec.source}: magnetometer is constant (stuck sensor?) although the "
                                           "gyroscope shows the phone turning: per-axis std "), w
    # batch still runs with the field, as the streaming PDR (which cannot know it ahead) must: a warning only
    assert res.heading_mode == "absolute"
    # without a gyroscope nothing tells a still phone from a stuck sensor: a real field is never that constant
    w = run_pdr(_with(rec, stuck_mag, gyr=None), PDRConfig(heading_mode="initial")).meta["warnings"]
    assert len(w) == 1 and w[0].startswith(f"{rec.source}: magnetometer is constant (stuck sensor?): per-axis std"), w
    # one varying axis is a working sensor (a phone lying flat keeps its vertical axis nearly constant)
    flat = rec.mag.copy()
    flat[:, 2] = flat[0, 2]
    assert run_pdr(_with(rec, flat)).meta["warnings"] == []
    assert MAG_STUCK_STD_UT < 0.01


def test_constant_field_of_a_phone_that_does_not_turn_is_no_warning():
    """Noise-free straight walk: the field rightly stays constant (the gyroscope, too)."""
    rec = synthetic_walk(duration_s=6.0)
    assert np.all(np.std(rec.mag, axis=0) < MAG_STUCK_STD_UT)
    assert run_pdr(rec).meta["warnings"] == []
    still = _with(rec, rec.mag, gyr=rec.gyr + np.random.default_rng(1).normal(0, 0.002, rec.gyr.shape))
    assert run_pdr(still).meta["warnings"] == []   # gyro noise alone is no turn
    # nor is a gyro bias of 0.01 rad/s
    assert run_pdr(_with(rec, rec.mag, gyr=rec.gyr + 0.01)).meta["warnings"] == []


@pytest.mark.parametrize("n, warned", [(199, True), (200, False), (201, False)])
def test_short_recording_warning_counts_the_window_samples(n, warned):
    """200 samples at 100 Hz (1.99 s) fill the 2 s reference window: no 'shorter than' warning."""
    rec = synthetic_walk(duration_s=(n - 1) / 100.0, fs=100.0)
    assert rec.n == n
    res = run_pdr(rec, PDRConfig(mdr_ref="window"))
    assert round((res.mdr_reference.t1 - res.mdr_reference.t0) * rec.fs) + 1 == min(n, 200)
    short = [s for s in res.meta["warnings"] if "magnetic reference" in s]
    assert bool(short) == warned, res.meta["warnings"]
    if warned:
        assert short[0] == (f"{rec.source}: recording has 199 samples (1.98 s), fewer than the 200 of the 2 s needed "
                            "for a magnetic reference (mdr_ref_window_s); the reference is taken from all samples")


def test_cli_non_finite_declination_is_one_line_exit_2(tmp_path):
    from tests.pdr.test_pdr_cli import _phyphox_walk, _run

    d = _phyphox_walk(tmp_path / "walk")
    out = tmp_path / "res" / "walk.json"
    p = _run(f"recording={d}", f"output={out}", "plot=false", "pdr.declination_deg=nan", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = [s for s in p.stderr.splitlines() if s.strip()]
    assert len(lines) == 1 and "PDRConfig.declination_deg must be a finite number, got nan" in lines[0], p.stderr
    assert not out.exists()
