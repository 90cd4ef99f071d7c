"""MDR-PDR benchmark: throughput per stage (samples/s) and the results on the real recordings.

    .venv/bin/python benchmarks/bench_pdr.py [--samples 180000] [--no-real] [--sweep]

Speed: a 30-minute, 100 Hz, 9-axis walk (180 000 samples; the aymdi-loop recording tiled, or a
synthetic walk when ../shared is absent; ``--samples`` sets the length). numba functions are
compiled (or loaded from the cache, ``cache=True``) by a warm-up call before timing; every figure
is the best of several runs on one core, in CPU time of the process (``time.process_time``): 5
runs per stage, 3 for the two StreamingPDR rows (one sample per push: the first 20 000 samples,
scaled to the whole walk), 2 for the reference AHRS; every rate divides the samples actually run
by that time. Compared with imufusion (x-io's C AHRS, driven sample by sample from Python, as its
API requires; the first 30 000 samples) and ahrs' pure-Python Madgwick (the first 3 000).

Real recordings (../shared/data/imu): aymdi-loop (steps, distance, loop closure), oxford
step-counter (step counts), IPIN 2023 (75th-percentile error at the POSI points, with and without
MDR, absolute heading with the venue's +4.0 deg declination and heading aligned on the first segment), xio
(MDR detector vs imufusion's magnetometer rejection). ``--sweep`` adds the sensitivity grid of the
band detector (``pdr=band``: hold, T_m, T_I; the grid that chose the band defaults before the nested
cross-validation of ``python -m src.pdr.crossval`` chose today's).
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from src.imu import Recording, load_recording  # noqa: E402
from src.pdr.crossval import IPIN_DECLINATION_DEG  # noqa: E402
from src.pdr.config import PDRConfig  # noqa: E402
from src.pdr.core import PDRCore, learn_mdr_reference  # noqa: E402
from src.pdr.evaluate import evaluate_pdr  # noqa: E402
from src.pdr.madgwick import ecompass_quaternion, madgwick_filter  # noqa: E402
from src.pdr.online import StreamingPDR  # noqa: E402
from src.pdr.pipeline import assemble_result, run_pdr, start_of  # noqa: E402
from src.pdr.step_length import calibrate_weinberg_k, calibrate_weinberg_k_segments  # noqa: E402
from tests.pdr.synthetic_walk import synthetic_walk  # noqa: E402

DATA = (REPO / ".." / "shared" / "data" / "imu").resolve()
IPIN = DATA / "ipin2023" / "IPIN2023_T3_TrainingTrial01_repetition01.txt"


def best_of(fn, reps: int = 5) -> float:
    """Best of ``reps`` runs, in CPU seconds of this process (``time.process_time``): on a shared,
    oversubscribed machine wall time mostly measures the other processes."""
    times = []
    for _ in range(reps):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def long_walk(n: int) -> tuple[Recording, str]:
    src = DATA / "aymdi-loop"
    if src.is_dir():
        base = load_recording(src)
        what = f"aymdi-loop tiled x{int(np.ceil(n / base.n))}"
    else:
        base = synthetic_walk(duration_s=120.0, yaw_rate=0.05, noise={"acc": 0.3, "gyr": 0.01, "mag": 0.5})
        what = "synthetic walk tiled"
    reps = int(np.ceil(n / base.n))
    tile = lambda x: np.tile(x, (reps, 1))[:n]
    return Recording(t=np.arange(n) / 100.0, fs=100.0, acc=tile(base.acc), gyr=tile(base.gyr), mag=tile(base.mag),
                     name="long"), what


def speed(n: int) -> None:
    rec, what = long_walk(n)
    cfg = PDRConfig()
    minutes = n / rec.fs / 60
    print(f"## Throughput: {n} samples of 100 Hz 9-axis data ({minutes:.1f} min; {what}), one core\n")
    # warm-up (compile or load the numba cache)
    run_pdr(rec.slice_time(0, 30), cfg)
    madgwick_filter(rec.gyr[:100], rec.acc[:100], rec.mag[:100], 100.0)
    ref = learn_mdr_reference(rec.t, rec.acc, rec.gyr, rec.mag, cfg, rec.fs)
    q0 = ecompass_quaternion(rec.acc[0], rec.mag[0])

    def kernel(acc_only: bool = False):
        core = PDRCore(cfg, rec.fs, not acc_only, not acc_only, None if acc_only else ref, rec.acc[0],
                       None if acc_only else rec.mag[0], aligned=False)
        out, steps = core.process(rec.acc, None if acc_only else rec.gyr, None if acc_only else rec.mag)
        return core, out, steps

    core, out, steps = kernel()
    hde_cfg = replace(PDRConfig.preset("kf_hde"), hde_axis_deg=0.0)  # composed once, outside the timing
    rows = [
        ("MDR reference (numpy, first static window)", best_of(lambda: learn_mdr_reference(rec.t, rec.acc, rec.gyr, rec.mag, cfg, rec.fs))),
        ("Madgwick MARG alone (numba)", best_of(lambda: madgwick_filter(rec.gyr, rec.acc, rec.mag, 100.0, 0.05, q0))),
        ("step detection + Weinberg only (acc-only kernel)", best_of(lambda: kernel(acc_only=True))),
        ("full kernel: Madgwick + MDR + yaw variance + steps + lengths", best_of(kernel)),
        ("heading alignment + position integration", best_of(lambda: assemble_result(rec.t, out, steps, core, cfg, "absolute", None, start_of(cfg, rec)))),
        ("TOTAL run_pdr (all stages)", best_of(lambda: run_pdr(rec, cfg))),
        ("TOTAL run_pdr with heuristic drift elimination (pdr=kf_hde, axis 0)",
         best_of(lambda: run_pdr(rec, hde_cfg))),
    ]

    def stream_chunks(chunk: int):
        sp = StreamingPDR(cfg, rec.fs, reference=ref)
        for i in range(0, n, chunk):
            sp.push(rec.t[i:i + chunk], rec.acc[i:i + chunk], rec.gyr[i:i + chunk], rec.mag[i:i + chunk])
        sp.finish()
    rows.append(("StreamingPDR, 100-sample chunks", best_of(lambda: stream_chunks(100), reps=3)))
    m = min(20000, n)

    def stream_samples():
        sp = StreamingPDR(cfg, rec.fs, reference=ref)
        for k in range(m):
            sp.push(rec.t[k], rec.acc[k], rec.gyr[k], rec.mag[k])
    rows.append((f"StreamingPDR, one sample per push (first {m} samples, scaled)",
                 best_of(stream_samples, reps=3) * n / m))
    print("| stage | time for all samples (s) | samples/s |\n|---|---:|---:|")
    for name, dt in rows:
        print(f"| {name} | {dt:.4f} | {n / dt:,.0f} |")
    res = run_pdr(rec, cfg)
    print(f"\n({res.n_steps} steps; run_pdr on a {minutes:.1f}-minute walk: {rows[5][1]:.3f} s"
          f"{', target < 0.2 s for 30 minutes' if n >= 180_000 else ''})\n")

    print("## Reference AHRS implementations (same data)\n")
    try:
        import imufusion  # noqa: F401
        from benchmarks.pdr_compare import imufusion_run

        part = rec.slice_time(0, (min(30000, n) - 1) / rec.fs)
        dt = best_of(lambda: imufusion_run(part), reps=2)
        print(f"- imufusion Ahrs (C, magnetic rejection on; one Python call per sample as its API requires): "
              f"{part.n / dt:,.0f} samples/s ({part.n} samples)")
    except ImportError:
        print("- imufusion not installed")
    try:
        from benchmarks.pdr_compare import ahrs_madgwick

        part = rec.slice_time(0, (min(3000, n) - 1) / rec.fs)
        dt = best_of(lambda: ahrs_madgwick(part, 0.05, q0), reps=2)
        print(f"- ahrs.filters.Madgwick.updateMARG (pure Python): {part.n / dt:,.0f} samples/s ({part.n} samples)")
    except ImportError:
        print("- ahrs not installed")
    print(f"- ours, Madgwick alone: {n / rows[1][1]:,.0f} samples/s; whole MDR-PDR: {n / rows[5][1]:,.0f} samples/s\n")


def real() -> None:
    if not DATA.is_dir():
        print("(../shared/data/imu absent: real-recording results skipped)")
        return
    cfg = PDRConfig()
    print("## Real recordings (default PDRConfig)\n")
    ay = load_recording(DATA / "aymdi-loop", gt_steps=168, gt_distance=116.0, gt_closed_loop=True)
    for name, c in (("MDR-PDR", cfg), ("PDR without MDR", replace(cfg, use_mdr=False))):
        e = evaluate_pdr(run_pdr(ay, c), ay)
        print(f"- aymdi-loop, {name}: {e['steps']} steps (GT 168, error {e['step_count_error']:+d}); distance "
              f"{e['distance_m']:.1f} m (GT 116, {e['distance_error_pct']:+.1f} %); loop closure {e['loop_closure_m']:.2f} m "
              f"= {e['loop_closure_pct']:.2f} % of the distance")
    print("\n| step counting, same parameters for every carrying position | position | steps | GT | error |\n"
          "|---|---|---:|---:|---:|")
    e = evaluate_pdr(run_pdr(ay, cfg), ay)
    print(f"| aymdi-loop (phyphox) | in hand | {e['steps']} | 168 | {e['step_count_error_pct']:+.2f} % |")
    for f in sorted((DATA / "oxford-stepcounter").glob("*.csv")):
        r = load_recording(f)
        e = evaluate_pdr(run_pdr(r, cfg), r)
        pos = {"hand": "in hand", "frontpocket": "front trouser pocket"}.get(f.name.split("_")[1], f.name.split("_")[1])
        print(f"| oxford {f.name.split('_')[1]} | {pos} | {e['steps']} | {e['gt_steps']} | {e['step_count_error_pct']:+.2f} % |")
    print("\n(no bag / back-pocket / armband / neck-pouch traces with ground-truth counts are available)\n")
    ip = load_recording(IPIN)
    k_seg = calibrate_weinberg_k_segments(run_pdr(ip, cfg), ip.gt_points)
    k_all = calibrate_weinberg_k(ip, ip.gt_distance, cfg)
    k_ay = calibrate_weinberg_k(ay, 116.0, cfg)
    print(f"- Weinberg K from IPIN (segments between distinct POSI points): {k_seg:.4f} (default {cfg.weinberg_k}); "
          f"from the whole POSI polyline incl. the turnaround dwell: {k_all:.4f}; for reference only (NOT used), "
          f"K fitted to aymdi would be {k_ay:.4f}")
    print("\n| IPIN 2023 T3 trial 01 | heading | p75 error (m) | mean (m) | max (m) | magnetometer used |\n|---|---|---:|---:|---:|---:|")
    for hm in ("absolute", "gt_segment"):
        # each row is a preset as `python -m src.pdr pdr=<name>` composes it (conf/pdr/<name>.yaml)
        for name, c in (("PDR without MDR (Madgwick)", PDRConfig.preset("madgwick_no_mdr")),
                        ("PDR without MDR (kf filter)", PDRConfig.preset("no_mdr")),
                        ("MDR-PDR (kf, default)", cfg),
                        ("MDR-PDR (band, previous default)", PDRConfig.preset("band")),
                        ("MDR-PDR (paper, one-sided)", PDRConfig.preset("paper"))):
            r = run_pdr(ip, replace(c, heading_mode=hm, declination_deg=IPIN_DECLINATION_DEG))
            e = evaluate_pdr(r, ip)
            label = f"absolute (mag + {IPIN_DECLINATION_DEG} deg)" if hm == "absolute" else "aligned on 1st segment"
            print(f"| {name} | {label} | {e['p75_error_m']:.2f} | {e['mean_error_m']:.2f} | {e['max_error_m']:.2f} | "
                  f"{100 * r.alpha.mean():.0f} % |")
    print(f"\n(IPIN: {evaluate_pdr(run_pdr(ip, cfg), ip)['steps']} steps after the first POSI point, PDR distance "
          f"between first and last point {evaluate_pdr(run_pdr(ip, cfg), ip)['distance_between_gt_m']:.1f} m vs "
          f"{ip.gt_distance:.1f} m polyline)")
    xio_file = DATA / "xio-fusion" / "sensor_data.csv"
    if xio_file.is_file():
        from benchmarks.pdr_compare import compare_disturbance_flags, flag_overlap, imufusion_run

        x = load_recording(xio_file)
        res = run_pdr(x, PDRConfig.preset("band"))  # the band detector (pdr=band)
        print("\n## xio-fusion: MDR detector vs imufusion's magnetometer_ignored\n")
        for to in (5.0, 30.0):
            ifu = imufusion_run(x, magnetic_rejection=10.0, rejection_timeout_s=to)
            c = compare_disturbance_flags(x, res, ifu)
            a = flag_overlap(res.alpha == 0, ifu.magnetometer_ignored)
            iv = lambda L: ", ".join(f"{p:.1f}-{q:.1f}" for p, q in L if q - p >= 0.3)
            print(f"- imufusion magnetic_rejection=10, rejection_timeout={to:g} s: flags {100 * c['ref_fraction']:.1f} % "
                  f"({iv(c['imufusion_intervals_s'])}); detector flags {100 * c['pred_fraction']:.1f} % "
                  f"({iv(c['mdr_intervals_s'])})")
            print(f"  detector vs imufusion: Jaccard {c['jaccard']:.3f}, precision {c['precision']:.3f}, recall "
                  f"{c['recall']:.3f}, F1 {c['f1']:.3f}; alpha==0 (with the 2 s hold) vs imufusion: "
                  f"Jaccard {a['jaccard']:.3f}, precision {a['precision']:.3f}, recall {a['recall']:.3f}")
    print()


def sweep() -> None:
    ay = load_recording(DATA / "aymdi-loop", gt_steps=168, gt_distance=116.0, gt_closed_loop=True)
    ip = load_recording(IPIN)
    # the band detector (pdr=band) is the one whose hold and T_m / T_I these are; the default Kalman
    # offset filter (mdr_mode=kf) reads none of them, so a grid over it would vary nothing
    base = PDRConfig.preset("band")

    def ev(c):
        a = evaluate_pdr(run_pdr(ip, replace(c, heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG)), ip)["p75_error_m"]
        b = evaluate_pdr(run_pdr(ip, replace(c, heading_mode="gt_segment")), ip)["p75_error_m"]
        return a, b, evaluate_pdr(run_pdr(ay, c), ay)["loop_closure_pct"]

    print("## MDR sensitivity (IPIN p75 absolute / aligned, aymdi loop closure %); '+' = not worse than without MDR\n")
    print("| beta | hold s | T_m uT | T_I deg | IPIN abs | IPIN aligned | aymdi loop % | vs no-MDR |\n|---|---|---|---|---:|---:|---:|---|")
    for beta in (0.05, 0.1):
        n = ev(replace(base, beta=beta, use_mdr=False))
        print(f"| {beta} | no MDR | | | {n[0]:.2f} | {n[1]:.2f} | {n[2]:.2f} | |")
        for hold, tm, ti in itertools.product((0.0, 1.0, 2.0), (3.0, 5.0, 8.0), (5.0, 10.0)):
            m = ev(replace(base, beta=beta, mdr_hold_s=hold, mdr_t_m=tm, mdr_t_i_deg=ti))
            flag = "".join("+" if m[i] <= n[i] else "-" for i in range(3))
            print(f"| {beta} | {hold:g} | {tm:g} | {ti:g} | {m[0]:.2f} | {m[1]:.2f} | {m[2]:.2f} | {flag} |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=180_000)
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--sweep", action="store_true")
    a = ap.parse_args()
    if a.samples < 2:
        ap.error(f"--samples must be >= 2, got {a.samples}")
    speed(a.samples)
    if not a.no_real:
        real()
    if a.sweep and DATA.is_dir():
        sweep()


if __name__ == "__main__":
    main()
