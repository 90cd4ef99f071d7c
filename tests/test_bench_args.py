"""Benchmark scripts refuse counts < 1 at once (argparse: usage + one ``error:`` line, exit 2), instead of
an IndexError / KeyError / ``min() arg is an empty sequence`` / "inf ms" after the setup; and
``measure_imu_noise.py --help`` prints its help instead of running the measurement."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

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
