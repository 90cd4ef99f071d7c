"""Benchmark scripts refuse counts < 1 at once (argparse: usage + one ``error:`` line, exit 2), instead of
an IndexError / KeyError / ``min() arg is an empty sequence`` / "inf ms" after the setup; and
``measure_imu_noise.py --help`` prints its help instead of running the measurement."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import load_benchmark

REPO = Path(__file__).resolve().parents[1]


def _bench(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60, env={**os.environ, "OMP_NUM_THREADS": "1"})


@pytest.mark.parametrize("script, args, flag", [
    ("bench_fusion.py", ["--steps", "0"], "--steps"),
    ("bench_fusion.py", ["--repeat", "0", "--steps", "50"], "--repeat"),
    ("bench_fusion.py", ["--particles", "0", "--steps", "50"], "--particles"),
    ("bench_fusion.py", ["--minutes", "0"], "--minutes"),
    ("bench_fusion.py", ["--fixes", "-1", "--steps", "50"], "--fixes"),
    ("bench_render.py", ["--repeats", "0", "--poses", "2", "--preset", "tiny"], "--repeats"),
    ("bench_render.py", ["--poses", "0", "--preset", "tiny"], "--poses"),
    ("bench_retrieval.py", ["--repeats", "0", "--dim", "8", "--scales", "tokyo247", "--backends", "torch",
                            "--skip-gt"], "--repeats"),
    ("bench_retrieval.py", ["--dim", "0", "--skip-gt"], "--dim"),
    ("bench_retrieval.py", ["--k", "0", "--skip-gt"], "--k"),
])
def test_counts_below_one_are_parser_errors(script, args, flag):
    p = _bench(script, *args)
    assert p.returncode == 2, p.stdout + p.stderr
    errors = [ln for ln in p.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and f"error: {flag} must " in errors[0], p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""  # refused before any timing


def test_measure_imu_noise_help_does_not_measure():
    p = _bench("measure_imu_noise.py", "--help")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("usage:") and "--data" in p.stdout and "stationary" in p.stdout
    assert "fs=" not in p.stdout and "absent" not in p.stdout


def test_measure_imu_noise_reads_the_given_folder(tmp_path):
    p = _bench("measure_imu_noise.py", "--data", str(tmp_path))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert len(lines) == 6 and all(ln.endswith(": absent") for ln in lines)
    assert _bench("measure_imu_noise.py", "--bogus").returncode == 2


# ------------------------------------------------------------------ src.bench: speed.* checked ----

def _speed_cfg(**speed):
    from omegaconf import OmegaConf

    base = {"models": ["msgc"], "sizes": [[224, 224]], "batches": [1], "formats": ["nchw"], "dtypes": ["fp32"],
            "threads": 1, "repeats": 1, "min_time": 0.0}
    return OmegaConf.create({"speed": {**base, **speed}, "output": None})


@pytest.mark.parametrize("sizes, msg", [
    ([], "speed.sizes=[]: expected a non-empty list of [H, W]"),
    ([[-5, 64]], "speed.sizes[0]=[-5, 64]: expected [H, W] with both sides at least 32 pixels"),
    ([[0, 64]], "speed.sizes[0]=[0, 64]: expected [H, W] with both sides at least 32 pixels"),
    ([[224, 224], [1, 1]], "speed.sizes[1]=[1, 1]: expected [H, W] with both sides at least 32 pixels"),
    ([[224, 224], [64]], "speed.sizes[1]=[64]: expected [H, W], two integers"),
    (5, "speed.sizes=5: expected a non-empty list of [H, W]"),
])
def test_speed_sizes_are_checked_before_the_run(monkeypatch, sizes, msg):
    from src.models import speed
    from src.utils.errors import DataError

    monkeypatch.setattr(speed, "run_benchmark", lambda *a, **k: pytest.fail("benchmark ran on bad sizes"))
    with pytest.raises(DataError, match=re.escape(msg)):
        speed.run_speed(_speed_cfg(sizes=sizes))


def test_speed_a_plain_string_is_a_one_item_list(monkeypatch):
    from src.models import speed

    seen = {}

    def fake(names, sizes, batches, formats, dtypes, *rest):
        seen.update(names=names, sizes=sizes, formats=formats, dtypes=dtypes)
        return []
    monkeypatch.setattr(speed, "run_benchmark", fake)
    speed.run_speed(_speed_cfg(models="msgc", formats="channels_last", dtypes="bf16", sizes=[[48, 64]]))
    assert seen == {"names": ["msgc"], "sizes": [(48, 64)], "formats": ["channels_last"], "dtypes": ["bf16"]}


# -------------------------------------------------------------- bench_pdr / bench_render labels ----

def _load(script: str, monkeypatch):
    return load_benchmark(script, monkeypatch, script.replace(".py", "_under_test"))


def test_bench_pdr_speed_rates_use_the_samples_run(monkeypatch, capsys):
    """Every figure is a best-of in CPU time (no wall-clock row) and every rate divides the samples
    actually run: with best_of fixed at 1 s, each rate is a sample count."""
    bp = _load("bench_pdr.py", monkeypatch)
    calls = []

    def best_of(fn, reps=5):
        calls.append(reps)
        return 1.0
    monkeypatch.setattr(bp, "best_of", best_of)
    monkeypatch.setattr(bp.time, "perf_counter", lambda: pytest.fail("a row timed in wall-clock time"))
    # what runs outside best_of (warm-up, the kernel once, the step count): not timed, stubbed for speed
    from types import SimpleNamespace

    monkeypatch.setattr(bp, "run_pdr", lambda *a: SimpleNamespace(n_steps=0))
    monkeypatch.setattr(bp, "madgwick_filter", lambda *a, **k: None)
    monkeypatch.setattr(bp, "learn_mdr_reference", lambda *a, **k: None)
    monkeypatch.setattr(bp, "PDRCore", lambda *a, **k: SimpleNamespace(process=lambda *a: (None, None)))
    n = 1500
    bp.speed(n)
    out = capsys.readouterr().out
    assert "(0.2 min;" in out and "run_pdr on a 0.2-minute walk" in out and "30-minute" not in out
    assert f"| StreamingPDR, one sample per push (first {n} samples, scaled) | 1.0000 | 1,500 |" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("| ") and not ln.startswith("| stage")]
    assert len(rows) == 9 and all(ln.endswith("| 1.0000 | 1,500 |") for ln in rows), rows
    refs = [ln for ln in out.splitlines() if ln.startswith("- imufusion Ahrs") or ln.startswith("- ahrs.")]
    assert len(calls) == 9 + len(refs)
    for ln in refs:
        assert ln.endswith(": 1,500 samples/s (1500 samples)"), ln


def test_bench_pdr_band_rows_are_the_band_preset(monkeypatch, tmp_path, capsys):
    """The IPIN table's band row and the xio detector run `pdr=band` as conf/pdr/band.yaml composes it
    (gyro-bias learning and the adaptive step threshold off), not default + mdr_mode=band."""
    from dataclasses import replace
    from types import SimpleNamespace

    import numpy as np

    import benchmarks.pdr_compare as pc
    from src.pdr.config import PDRConfig
    from src.pdr.crossval import IPIN_DECLINATION_DEG

    bp = _load("bench_pdr.py", monkeypatch)
    (tmp_path / "xio-fusion").mkdir()
    (tmp_path / "xio-fusion" / "sensor_data.csv").write_text("")
    monkeypatch.setattr(bp, "DATA", tmp_path)
    runs = []

    class Zero(dict):
        def __missing__(self, key):
            return 0

    rec = SimpleNamespace(gt_points=None, gt_distance=1.0)
    monkeypatch.setattr(bp, "load_recording", lambda *a, **k: rec)
    monkeypatch.setattr(bp, "run_pdr", lambda r, c: runs.append(c) or SimpleNamespace(alpha=np.ones(4)))
    monkeypatch.setattr(bp, "evaluate_pdr", lambda *a: Zero())
    monkeypatch.setattr(bp, "calibrate_weinberg_k", lambda *a: 0.45)
    monkeypatch.setattr(bp, "calibrate_weinberg_k_segments", lambda *a: 0.45)
    monkeypatch.setattr(pc, "imufusion_run", lambda *a, **k: SimpleNamespace(magnetometer_ignored=np.zeros(4, bool)))
    monkeypatch.setattr(pc, "compare_disturbance_flags", lambda *a: Zero(imufusion_intervals_s=[], mdr_intervals_s=[]))
    monkeypatch.setattr(pc, "flag_overlap", lambda *a: Zero())
    bp.real()
    assert "MDR-PDR (band, previous default)" in capsys.readouterr().out
    band = PDRConfig.preset("band")
    assert band.gyro_bias_tau_s == 0.0 and band.step_rel_threshold == 0.0  # what differs from the default
    for hm in ("absolute", "gt_segment"):
        assert replace(band, heading_mode=hm, declination_deg=IPIN_DECLINATION_DEG) in runs
    assert runs[-1] == band  # xio: the band detector
    assert replace(PDRConfig(), mdr_mode="band", mdr_hold_s=2.0, heading_mode="absolute",
                   declination_deg=IPIN_DECLINATION_DEG) not in runs


def test_bench_render_prints_the_passes_it_runs(monkeypatch, capsys):
    br = _load("bench_render.py", monkeypatch)
    passes = []
    fake_city = type("FakeCity", (), {"seg_a": [], "spr_xy": []})
    monkeypatch.setattr(br.SyntheticCity, "generate", staticmethod(lambda **k: fake_city()))
    monkeypatch.setattr(br, "_poses", lambda c, n: [])
    monkeypatch.setattr(br, "_time", lambda c, p, cond, w, h, repeats, effects=None:
                        passes.append((w, repeats)) or (1.0, 1.0))
    monkeypatch.setattr(sys, "argv", ["bench_render.py", "--repeats", "4", "--poses", "1"])
    br.main()
    out = capsys.readouterr().out
    printed = [(int(m.group(1)), int(m.group(2)))
               for m in re.finditer(r"render (\d+)x\d+ \w+ *: .*min of (\d+) passes", out)]
    assert len(printed) == 6 and printed == passes[:6], (printed, passes)
    assert (640, 2) in printed and (224, 4) in printed
