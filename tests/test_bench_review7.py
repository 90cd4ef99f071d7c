"""Benchmark scripts (review 7): bad counts and choices are argparse errors before any work (exit 2, one
``error:`` line), bench_localize times fusion=default (the two-track bank), bench_fusion --steps N runs N
steps, measure_imu_noise reads .xz files without leaving temporary copies, oxford_positions refuses a
stats.csv row with no steps."""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tests.conftest import load_benchmark

REPO = Path(__file__).resolve().parents[1]


def _load(script: str, monkeypatch):
    return load_benchmark(script, monkeypatch, script.replace(".py", "_review7"))


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _no_work(*a, **k):
    pytest.fail("the benchmark started its work on bad arguments")


def _refused(capsys, call, flag: str) -> None:
    with pytest.raises(SystemExit) as e:
        call()
    assert e.value.code == 2
    out = capsys.readouterr()
    errors = [ln for ln in out.err.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and f"error: {flag}" in errors[0], out.err
    assert out.out == ""


def _run_main(monkeypatch, mod, script: str, args: list[str]):
    monkeypatch.setattr(sys, "argv", [script, *args])
    return mod.main()


# ------------------------------------------------------------------------------------ bench_train ----

@pytest.mark.parametrize("args, flag", [
    (["--repeats", "0"], "--repeats must be >= 1"),
    (["--queries", "0"], "--queries must be >= 1"),
    (["--threads", "0"], "--threads must be >= 1"),
    (["--negs", "0"], "--negs must be >= 1"),
    (["--size", "8", "8"], "--size must be H W with both sides at least 32 pixels, got 8 8"),
    (["--size", "31", "64"], "--size must be H W with both sides at least 32 pixels, got 31 64"),
])
def test_bench_train_refuses_bad_counts(monkeypatch, capsys, args, flag):
    bt = _load("bench_train.py", monkeypatch)
    monkeypatch.setattr(bt, "run", _no_work)
    _refused(capsys, lambda: bt.main(["--models", "msgc", "--min-time", "0", *args]), flag)


# --------------------------------------------------------------------------------- bench_retrieve ----

@pytest.mark.parametrize("args, flag", [
    (["--images", "2"], "--images must be >= 4, got 2"),
    (["--images", "0"], "--images must be >= 4, got 0"),
    (["--queries", "0"], "--queries must be >= 1"),
    (["--threads", "0"], "--threads must be >= 1"),
    (["--size", "120"], "--size must be HxW with both sides at least 32 pixels (e.g. 120x160), got '120'"),
    (["--size", "16x160"], "--size must be HxW"),
    (["--size", "axb"], "--size must be HxW"),
])
def test_bench_retrieve_refuses_before_rendering(monkeypatch, capsys, args, flag):
    from src.data.synthetic import SyntheticCity

    br = _load("bench_retrieve.py", monkeypatch)
    monkeypatch.setattr(SyntheticCity, "generate", staticmethod(_no_work))
    _refused(capsys, lambda: _run_main(monkeypatch, br, "bench_retrieve.py", args), flag)


# -------------------------------------------------------------------------------------- bench_pdr ----

@pytest.mark.parametrize("n", ["0", "-5", "1"])
def test_bench_pdr_refuses_fewer_than_two_samples(monkeypatch, capsys, n):
    bp = _load("bench_pdr.py", monkeypatch)
    monkeypatch.setattr(bp, "speed", _no_work)
    monkeypatch.setattr(bp, "real", _no_work)
    _refused(capsys, lambda: _run_main(monkeypatch, bp, "bench_pdr.py", ["--samples", n, "--no-real"]),
             f"--samples must be >= 2, got {n}")


# --------------------------------------------------------------------------------- bench_localize ----

@pytest.mark.parametrize("args, flag", [
    (["--threads", "0"], "--threads must be >= 1, got 0"),
    (["--samples", "0"], "--samples must be >= 1, got 0"),
    (["--ckpt", "no/such.ckpt"], "--ckpt no/such.ckpt: no such file"),
])
def test_bench_localize_refuses_before_simulating(monkeypatch, capsys, tmp_path, args, flag):
    bl = _load("bench_localize.py", monkeypatch)
    monkeypatch.setattr("src.localization.walk.simulate_walk", _no_work)
    _refused(capsys, lambda: _run_main(monkeypatch, bl, "bench_localize.py", ["--data-root", str(tmp_path), *args]),
             flag)


def test_bench_localize_ckpt_needs_the_city_database(monkeypatch, capsys, tmp_path):
    bl = _load("bench_localize.py", monkeypatch)
    monkeypatch.setattr("src.localization.walk.simulate_walk", _no_work)
    ckpt = tmp_path / "m.ckpt"
    ckpt.write_bytes(b"")
    _refused(capsys, lambda: _run_main(monkeypatch, bl, "bench_localize.py",
                                       ["--data-root", str(tmp_path / "city"), "--ckpt", str(ckpt)]),
             "--ckpt needs the city's database")


def test_bench_localize_times_the_default_filter(monkeypatch, capsys, tmp_path):
    """The fused methods timed are those of fusion=default (conf/fusion/default.yaml: filter imm, the
    two-track bank), not the one-track EKF of a bare FusionConfig(). Data generation is stubbed."""
    from benchmarks.bench_fusion import default_config
    from src.data.synthetic import SyntheticCity

    bl = _load("bench_localize.py", monkeypatch)
    walk = SimpleNamespace(recording=SimpleNamespace(n=10, duration=60.0), beacons=[], distance=1.0, step_t=[])
    monkeypatch.setattr(SyntheticCity, "generate", staticmethod(lambda **k: object()))
    monkeypatch.setattr("src.localization.walk.simulate_walk", lambda city, cfg: walk)
    monkeypatch.setattr("src.localization.walk.render_beacons", lambda city, beacons: [])
    monkeypatch.setattr(bl, "_untrained", lambda db, n: _Obs(n))
    seen = []
    monkeypatch.setattr("src.localization.methods.run_methods", lambda w, c, pdr, fusion: seen.append(fusion))
    _run_main(monkeypatch, bl, "bench_localize.py", ["--data-root", str(tmp_path), "--threads", "1",
                                                     "--samples", "5"])
    assert len(seen) == 4 and all(f == default_config() for f in seen)   # warm-up + best of 3
    assert seen[0].filter == "imm"
    assert "fusion=default (filter: imm, conf/fusion/default.yaml)" in capsys.readouterr().out


class _Obs:
    def __init__(self, n: int):
        self.db_desc = np.zeros((n, 4), np.float32)

    def __call__(self, beacons, images):
        return []


# ----------------------------------------------------------------------------------- bench_fusion ----

@pytest.mark.parametrize("steps", [15, 115])
def test_bench_fusion_steps_runs_that_many_steps(monkeypatch, capsys, steps):
    bf = _load("bench_fusion.py", monkeypatch)
    _run_main(monkeypatch, bf, "bench_fusion.py", ["--steps", str(steps), "--repeat", "1", "--particles", "10",
                                                   "--fixes", "1"])
    first = capsys.readouterr().out.splitlines()[0]
    assert f" {steps} steps, 1 fixes" in first, first


# ------------------------------------------------------------------ bench_render / bench_retrieval ----

def test_bench_render_unknown_preset_is_a_parser_error(monkeypatch, capsys):
    br = _load("bench_render.py", monkeypatch)
    monkeypatch.setattr(br.SyntheticCity, "generate", staticmethod(_no_work))
    _refused(capsys, lambda: _run_main(monkeypatch, br, "bench_render.py", ["--preset", "foo"]),
             "argument --preset: invalid choice: 'foo'")


def _retrieval(monkeypatch):
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")   # the script sets them on import
    mod = _load("bench_retrieval.py", monkeypatch)
    monkeypatch.setattr(mod, "bench_search", _no_work)
    monkeypatch.setattr(mod, "bench_ground_truth", _no_work)
    return mod


def test_bench_retrieval_unknown_device_is_a_parser_error(monkeypatch, capsys):
    mod = _retrieval(monkeypatch)
    _refused(capsys, lambda: _run_main(monkeypatch, mod, "bench_retrieval.py", ["--device", "foo", "--skip-gt"]),
             "argument --device: invalid choice: 'foo'")


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_bench_retrieval_cuda_without_a_device_is_refused(monkeypatch, capsys):
    mod = _retrieval(monkeypatch)
    _refused(capsys, lambda: _run_main(monkeypatch, mod, "bench_retrieval.py", ["--device", "cuda", "--skip-gt"]),
             "--device cuda: no CUDA device is available")


# ------------------------------------------------------------------------------- measure_imu_noise ----

def test_measure_imu_noise_help_describes_the_windows(monkeypatch, capsys):
    mn = _load("measure_imu_noise.py", monkeypatch)
    with pytest.raises(SystemExit):
        mn.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "quietest 1-s windows" in text and "below 0.1 rad/s" in text and "10 %" in text
    assert "0.05 rad/s" not in text and "min_s" not in text and "0.15 m/s^2" not in text


def test_measure_imu_noise_reads_xz_without_temporary_copies(monkeypatch, tmp_path, capsys):
    import shutil

    mn = _load("measure_imu_noise.py", monkeypatch)
    data = tmp_path / "imu"
    f = data / "ipin2023" / "more" / "IPIN2023_T3_TrainingTrial02_repetition01.txt.xz"
    f.parent.mkdir(parents=True)
    shutil.copy(REPO / "tests" / "fixtures" / "imu" / "ipin_excerpt.txt.xz", f)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    mn.main(["--data", str(data)])
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("ipin2023/more/") and "Trial02" in ln]
    assert line and ("fs=100 Hz" in line[0] or line[0].endswith("no stationary segment")), line
    assert list(tmp.iterdir()) == []


# -------------------------------------------------------------------------------- oxford_positions ----

def test_oxford_positions_refuses_a_row_with_no_steps(monkeypatch, tmp_path, capsys):
    from tests.pdr.synthetic_walk import synthetic_walk

    root = tmp_path / "optimisation"
    d = root / "data" / "W_0"
    d.mkdir(parents=True)
    walk = synthetic_walk(duration_s=5.0, fs=200.0, step_freq=1.8, amp=2.5, seed=3)
    ts = (1_000_000_000 + walk.t * 1e9).astype(np.int64)
    rows = (f"{t},3,{x:.6f},{y:.6f},{z:.6f}\n" for t, (x, y, z) in zip(ts, walk.acc))
    (d / "accelerometer.csv").write_text("".join(rows))
    (root / "stats.csv").write_text("#dir, user, phone, position, surface, duration(s), steps\n"
                                    "W_0, X, Pixel, Hand, Hard, 5, 0\n")
    op = _load("oxford_positions.py", monkeypatch)
    assert op.main(["--root", str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {root / 'stats.csv'}: line 2: steps must be > 0, got 0"]
