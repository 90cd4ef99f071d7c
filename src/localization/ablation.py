"""The paper's ablation end to end on simulated city walks (``python -m src.localize``).

For each walk seed: simulate the walk through the test district (:mod:`.walk`), render the beacon
frames (``vpr=model`` only), turn them into candidate lists (:mod:`.observer`), run PDR, MDR-PDR
and the fused methods (:mod:`.methods`), score them at every step and at the checkpoints. Report
per method the mean +/- std over seeds of p50/p75/p95, the p75 improvement of PDR-VPR (GES) over
MDR-PDR, beacon recall (rank 1 within 25 m, pooled over the walks) and the GES decisions. Outputs (``out``):
``localize.json``, ``localize.md``, ``trajectories.png`` (city map, first seed; beacons
recognised red, unrecognised green), ``error_cdf.png`` (errors at every step, seeds pooled) and
``tensorboard/``.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from src.localization.methods import error_stats, ges_outcomes, run_methods
from src.localization.observer import beacon_recall
from src.localization.walk import WalkConfig, render_beacons, simulate_walk

__all__ = ["run_ablation", "observer_for_seed", "fused_methods", "markdown_table", "write_outputs", "GES_METHOD",
           "BASE_METHOD", "EXTENDED_METHOD"]

GES_METHOD = "PDR-VPR (GES)"
BASE_METHOD = "MDR-PDR"
#: the files :func:`write_outputs` writes (besides ``tensorboard/``)
OUTPUT_FILES = ("localize.json", "localize.md", "error_cdf.png", "trajectories.png")
_EVENTS = "events.out.tfevents.*"   #: TensorBoard's event files in ``tensorboard/``
#: the row of the composed fusion= config (``methods``' ``{base: fusion}``), named after its filter:
#: "PDR-VPR (EKF)" for the default (imm, the two-track EKF bank) and ekf, "PDR-VPR (PF)" with fusion=pf,
#: "PDR-VPR (EKF + RTS, offline)" with fusion.filter=ekf fusion.smoother=rts (as the semi-real row)
EXTENDED_METHOD = "PDR-VPR (EKF)"
FILTER_LABELS = {"imm": "EKF", "ekf": "EKF", "pf": "PF"}
SMOOTHER_LABELS = {"rts": " + RTS, offline"}   #: appended to the filter's label (smoother "none": nothing)
CDF_METHODS = ("PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (GES)", "PDR-VPR (EKF)", "PDR-VPR (PF)",
               "PDR-VPR (EKF + RTS, offline)")


def fused_methods(fusion: Any, fused: Mapping[str, Mapping[str, Any]] | None) -> dict[str, Any]:
    """``fused`` (None: :data:`src.localization.methods.DEFAULT_FUSED`) with the composed filter's row
    (:data:`EXTENDED_METHOD`, ``{base: fusion}``) named after the filter and smoother it runs (``fusion.filter`` /
    ``fusion.smoother``, or the row's own overrides): ``PDR-VPR (PF)`` for the particle filter, ``PDR-VPR (EKF)``
    for ekf / imm, ``PDR-VPR (EKF + RTS, offline)`` for ekf smoothed by RTS. A name another row already has is
    kept as it is."""
    from src.localization.methods import DEFAULT_FUSED

    specs = dict(fused if fused is not None else DEFAULT_FUSED)
    out: dict[str, Any] = {}
    for name, spec in specs.items():
        label = name
        if name == EXTENDED_METHOD and isinstance(spec, Mapping) and spec.get("base") == "fusion":
            filt = str(spec.get("filter", getattr(fusion, "filter", "ekf")))
            smoother = str(spec.get("smoother", getattr(fusion, "smoother", "none")))
            cand = f"PDR-VPR ({FILTER_LABELS.get(filt, filt.upper())}{SMOOTHER_LABELS.get(smoother, '')})"
            if cand not in specs:
                label = cand
        out[label] = spec
    return out


def _mean_std(v: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(v, dtype=np.float64)
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


def _count(recall: Mapping[str, Any], key: str) -> int:
    """``beacon_recall``'s count ``key`` ("beacons" / "covered"); 0 where it has none."""
    return int(recall.get(key, 0) or 0)


def _recall_counts(per_seed: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """The beacon counts of all walks together: beacons, covered ones, and those with rank 1 within 25 m
    (``right``; ``right_covered`` among the covered), from each walk's :func:`beacon_recall` (rate x count)."""
    out = {"beacons": 0, "covered": 0, "right": 0, "right_covered": 0}
    for r in per_seed:
        rc = r["recall"]
        for n_key, rate_key, right_key in (("beacons", "recall_all", "right"),
                                           ("covered", "recall_covered", "right_covered")):
            n = _count(rc, n_key)
            out[n_key] += n
            out[right_key] += int(round(float(rc[rate_key]) * n)) if n else 0
    return out


def observer_for_seed(observer: Any, seed: int) -> Any:
    """``observer`` reseeded with one walk's seed (a copy; an observer without a ``seed``, e.g. the model,
    is returned as is): each walk's candidate lists depend on that walk's own seed only, so its row is the
    same whichever run (``walk.seed``, ``walks``) it is part of."""
    if not hasattr(observer, "seed"):
        return observer
    import copy

    o = copy.copy(observer)
    o.seed = int(seed)
    return o


def run_ablation(city: Any, observer: Any, walk_cfg: WalkConfig, seeds: Sequence[int], pdr: Any, fusion: Any,
                 fused: Mapping[str, Mapping[str, Any]] | None = None, db_xy: np.ndarray | None = None,
                 needs_images: bool = False, keep_first: bool = True) -> dict[str, Any]:
    """Run every method on the walks of ``seeds``; returns the JSON-able report (+ ``_first``: the
    first seed's walk, candidates and trajectories for the plots)."""
    import dataclasses

    per_seed: list[dict[str, Any]] = []
    pooled: dict[str, list[np.ndarray]] = {}
    timings = {"simulate_s": 0.0, "render_s": 0.0, "vpr_s": 0.0, "methods_s": 0.0}
    first = None
    fused = fused_methods(fusion, fused)
    for seed in seeds:
        t0 = time.perf_counter()
        walk = simulate_walk(city, dataclasses.replace(walk_cfg, seed=int(seed)), db_xy=db_xy)
        t1 = time.perf_counter()
        images = render_beacons(city, walk.beacons) if needs_images else None
        t2 = time.perf_counter()
        cands = observer_for_seed(observer, seed)(walk.beacons, images)
        t3 = time.perf_counter()
        trajs = run_methods(walk, cands, pdr, fusion, fused)
        t4 = time.perf_counter()
        timings["simulate_s"] += t1 - t0
        timings["render_s"] += t2 - t1
        timings["vpr_s"] += t3 - t2
        timings["methods_s"] += t4 - t3
        row: dict[str, Any] = {"seed": int(seed), "distance_m": walk.distance, "duration_s": float(walk.t[-1]),
                               "steps": int(len(walk.step_t)), "samples": int(walk.recording.n),
                               "recall": beacon_recall(walk.beacons, cands), "methods": {}}
        for name, tr in trajs.items():
            st = error_stats(walk, tr)
            pooled.setdefault(name, []).append(st.pop("errors_steps"))
            st.pop("errors_checkpoints")
            row["methods"][name] = st
            if tr["pdr"] is not None:
                row["methods"][name]["steps_detected"] = int(tr["pdr"].n_steps)
        if GES_METHOD in trajs:
            row["ges"] = ges_outcomes(walk.beacons, cands, trajs[GES_METHOD]["fusion"])
        row["beacon_kinds"] = {k: int(sum(b.kind == k for b in walk.beacons)) for k in ("street", "park", "lakeside",
                                                                                           "outside")}
        row["uncovered_beacons"] = int(sum(not b.covered for b in walk.beacons))
        per_seed.append(row)
        if keep_first and first is None:
            first = {"walk": walk, "candidates": cands, "trajectories": trajs}
    names = list(per_seed[0]["methods"])
    summary: dict[str, Any] = {}
    for name in names:
        s: dict[str, Any] = {}
        for where in ("steps", "checkpoints"):
            for p in ("p50", "p75", "p95"):
                m, sd = _mean_std([r["methods"][name][where][p] for r in per_seed])
                s[f"{where}_{p}_mean"], s[f"{where}_{p}_std"] = m, sd
        summary[name] = s
    improvement = None
    if GES_METHOD in summary and BASE_METHOD in summary:
        imp = [100.0 * (1.0 - r["methods"][GES_METHOD]["steps"]["p75"] / r["methods"][BASE_METHOD]["steps"]["p75"])
               for r in per_seed]
        m, sd = _mean_std(imp)
        improvement = {"per_seed": imp, "mean": m, "std": sd}
    counts = _recall_counts(per_seed)
    walk_rates = [r["recall"]["recall_covered"] for r in per_seed if _count(r["recall"], "covered") > 0]
    report: dict[str, Any] = {
        "seeds": [int(s) for s in seeds], "methods": summary, "per_seed": per_seed,
        "p75_improvement_ges_over_mdr_pct": improvement,
        # pooled over the walks: right / covered beacons of all walks together (NaN: no covered beacon at all)
        "beacon_recall_covered": (counts["right_covered"] / counts["covered"] if counts["covered"] else float("nan")),
        "beacon_recall_all": counts["right"] / counts["beacons"] if counts["beacons"] else float("nan"),
        "beacon_counts": counts,
        # the mean of the per-walk rates, over the walks with a covered beacon (None: none has one)
        "beacon_recall_covered_mean_of_walks": float(np.mean(walk_rates)) if walk_rates else None,
        "ges": {k: int(sum(r.get("ges", {}).get(k, 0) for r in per_seed))
                for k in ("accepted", "accepted_right", "rejected", "rejected_right")},
        "timings_s": timings, "observer": getattr(observer, "name", type(observer).__name__),
        "condition": walk_cfg.condition, "filter": getattr(fusion, "filter", None),
        "smoother": getattr(fusion, "smoother", None),
        "pooled_step_errors": {k: np.concatenate(v) for k, v in pooled.items()},
    }
    if first is not None:
        report["_first"] = first
    return report


def markdown_table(rep: Mapping[str, Any]) -> str:
    """Rows = methods; p50/p75/p95 at every step and p75 at the checkpoints, mean ± std over seeds."""
    n = len(rep["seeds"])
    lines = ["| method | p50 (m) | p75 (m) | p95 (m) | p75 at checkpoints (m) |", "|---|---|---|---|---|"]
    for name, s in rep["methods"].items():
        cells = [f"{s[f'steps_{p}_mean']:.2f} ± {s[f'steps_{p}_std']:.2f}" for p in ("p50", "p75", "p95")]
        cells.append(f"{s['checkpoints_p75_mean']:.2f} ± {s['checkpoints_p75_std']:.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    imp = rep.get("p75_improvement_ges_over_mdr_pct")
    g = rep["ges"]
    d = np.mean([r["distance_m"] for r in rep["per_seed"]])
    lines.append(f"Errors at every step of {n} walk(s) of {d:.0f} m (mean ± std over seeds), "
                 f"VPR: {rep['observer']}, condition: {rep['condition']}"
                 + (f", fusion.filter: {rep['filter']}" if rep.get("filter") else "")
                 + (f", fusion.smoother: {rep['smoother']}" if rep.get("smoother") not in (None, "none") else "")
                 + ".")
    if imp is not None:
        lines.append(f"p75 improvement of {GES_METHOD} over {BASE_METHOD}: {imp['mean']:.1f} ± {imp['std']:.1f} % "
                     f"(paper: 46.86 %).")
    c = rep.get("beacon_counts")

    def pct(v: Any, right: str, n: str) -> str:
        v = float("nan") if v is None else float(v)
        cell = "n/a" if not np.isfinite(v) else f"{100 * v:.1f} %"
        return cell + (f" ({c[right]} of {c[n]})" if c else "")

    lines.append(f"Beacon recall (rank 1 within 25 m, pooled over the walks): "
                 f"{pct(rep['beacon_recall_covered'], 'right_covered', 'covered')} of the covered beacons, "
                 f"{pct(rep['beacon_recall_all'], 'right', 'beacons')} of all; GES accepted {g['accepted']} "
                 f"({g['accepted_right']} right), rejected {g['rejected']} ({g['rejected_right']} right: rank 1 wrong).")
    return "\n".join(lines)


def write_outputs(rep: dict[str, Any], out: str | Path, city: Any, db_xy: np.ndarray | None = None,
                  plots: bool = True, tensorboard: bool = True) -> dict[str, str]:
    """Write localize.json / localize.md / trajectories.png / error_cdf.png / tensorboard/ into ``out``.

    They replace a previous run's as one set (:func:`src.utils.io.output_set`): a failed or interrupted run
    leaves the previous set whole; a file this run skips (``plots=false``, ``tensorboard=false``) and the
    previous run's TensorBoard event files are removed once the new set is in place (nothing else in ``out``,
    nor in ``tensorboard/``, is touched)."""
    import tempfile

    from src.localization.plots import plot_city_walk, plot_error_cdf
    from src.utils.io import TMP_PREFIX, atomic_write_json, atomic_write_text, output_set

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tb_dir = out / "tensorboard"
    old_events = sorted(p for p in tb_dir.glob(_EVENTS) if p.is_file()) if tb_dir.is_dir() else []
    table = markdown_table(rep)
    files = {"json": str(out / "localize.json"), "table": str(out / "localize.md")}
    staged: dict[str, Path] = {}   # key -> the staged file (the figures, read back for TensorBoard)
    with output_set(stale=[out / n for n in OUTPUT_FILES] + old_events) as stage:
        if plots:
            errs = {k: v for k, v in rep["pooled_step_errors"].items() if k in CDF_METHODS}
            staged["cdf_png"] = plot_error_cdf(errs, stage(out / "error_cdf.png"),
                                               title=f"Errors at every step ({len(rep['seeds'])} walks pooled)",
                                               pooled=len(rep["seeds"]) > 1)
            files["cdf_png"] = str(out / "error_cdf.png")
            first = rep.get("_first")
            if first is not None:
                w = first["walk"]
                ok = [bool(np.linalg.norm(c[0] - b.xy) <= 25.0) for b, c in zip(w.beacons, first["candidates"])]
                trajs = {k: v["xy"] for k, v in first["trajectories"].items() if k in CDF_METHODS}
                staged["trajectory_png"] = plot_city_walk(city, w, trajs, ok, stage(out / "trajectories.png"),
                                                          db_xy=db_xy,
                                                          title=f"Walk seed {rep['seeds'][0]}: {w.distance:.0f} m")
                files["trajectory_png"] = str(out / "trajectories.png")
        if tensorboard:
            # the event files go to a scratch folder first, then into tensorboard/ with the set
            tb_staged: list[Path] = []
            with tempfile.TemporaryDirectory(prefix=TMP_PREFIX, dir=out) as scratch:
                try:
                    from torch.utils.tensorboard import SummaryWriter

                    wr = SummaryWriter(scratch)
                    for i, r in enumerate(rep["per_seed"]):
                        for name, m in r["methods"].items():
                            for p, v in m["steps"].items():
                                wr.add_scalar(f"localize/{name}/{p}", v, i)
                        wr.add_scalar("localize/beacon_recall_covered", r["recall"]["recall_covered"], i)
                    for key, png in staged.items():
                        from PIL import Image

                        wr.add_image(f"localize/{key}", np.asarray(Image.open(png).convert("RGB")), 0,
                                     dataformats="HWC")
                    wr.close()
                    for ev in sorted(Path(scratch).iterdir()):
                        tb_staged.append(tb_dir / ev.name)
                        shutil.move(ev, stage(tb_staged[-1]))  # a copy where tensorboard/ is on another filesystem
                    files["tensorboard"] = str(tb_dir)
                except Exception as exc:  # a convenience; never fail a run for it
                    for ev in tb_staged:   # nothing of it goes into the set
                        stage.discard(ev)
                    print(f"[warn] TensorBoard logging skipped: {exc}")
        jsonable = {k: v for k, v in rep.items() if not k.startswith("_") and k != "pooled_step_errors"}
        jsonable["table"] = table
        jsonable["files"] = files
        atomic_write_json(stage(out / "localize.json"), jsonable)
        atomic_write_text(stage(out / "localize.md"), table + "\n")
    if not tensorboard or "tensorboard" not in files:
        with contextlib.suppress(OSError):   # the previous run's events gone: tensorboard/ itself when empty
            tb_dir.rmdir()
    return files
