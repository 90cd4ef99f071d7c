"""The paper's ablation end to end on simulated city walks (``python -m src.localize``).

For each walk seed: simulate the walk through the test district (:mod:`.walk`), render the beacon
frames (``vpr=model`` only), turn them into candidate lists (:mod:`.observer`), run PDR, MDR-PDR
and the fused methods (:mod:`.methods`), score them at every step and at the checkpoints. Report
per method the mean +/- std over seeds of p50/p75/p95, the p75 improvement of PDR-VPR (GES) over
MDR-PDR, beacon recall (rank 1 within 25 m) and the GES decisions. Outputs (``out``):
``localize.json``, ``localize.md``, ``trajectories.png`` (city map, first seed; beacons
recognised red, unrecognised green), ``error_cdf.png`` (errors at every step, seeds pooled) and
``tensorboard/``.
"""
from __future__ import annotations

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
    rec = [r["recall"]["recall_covered"] for r in per_seed]
    report: dict[str, Any] = {
        "seeds": [int(s) for s in seeds], "methods": summary, "per_seed": per_seed,
        "p75_improvement_ges_over_mdr_pct": improvement,
        "beacon_recall_covered": _mean_std(rec)[0], "beacon_recall_all": _mean_std([r["recall"]["recall_all"]
                                                                                   for r in per_seed])[0],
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
    lines.append(f"Beacon recall (rank 1 within 25 m): {100 * rep['beacon_recall_covered']:.1f} % of the covered "
                 f"beacons, {100 * rep['beacon_recall_all']:.1f} % of all; GES accepted {g['accepted']} "
                 f"({g['accepted_right']} right), rejected {g['rejected']} ({g['rejected_right']} right: rank 1 wrong).")
    return "\n".join(lines)


def write_outputs(rep: dict[str, Any], out: str | Path, city: Any, db_xy: np.ndarray | None = None,
                  plots: bool = True, tensorboard: bool = True) -> dict[str, str]:
    """Write localize.json / localize.md / trajectories.png / error_cdf.png / tensorboard/ into ``out``."""
    from src.localization.plots import plot_city_walk, plot_error_cdf, remove_previous_outputs
    from src.utils.io import atomic_write_json, atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # a reused folder: nothing of the previous run (its table, a figure or event file this run skips) stays
    remove_previous_outputs(out, OUTPUT_FILES, tensorboard="tensorboard")
    table = markdown_table(rep)
    files = {"json": str(out / "localize.json"), "table": str(out / "localize.md")}
    if plots:
        errs = {k: v for k, v in rep["pooled_step_errors"].items() if k in CDF_METHODS}
        files["cdf_png"] = str(plot_error_cdf(errs, out / "error_cdf.png",
                                              title=f"Errors at every step ({len(rep['seeds'])} walks pooled)",
                                              pooled=len(rep["seeds"]) > 1))
        first = rep.get("_first")
        if first is not None:
            w = first["walk"]
            ok = [bool(np.linalg.norm(c[0] - b.xy) <= 25.0) for b, c in zip(w.beacons, first["candidates"])]
            trajs = {k: v["xy"] for k, v in first["trajectories"].items() if k in CDF_METHODS}
            files["trajectory_png"] = str(plot_city_walk(city, w, trajs, ok, out / "trajectories.png", db_xy=db_xy,
                                                         title=f"Walk seed {rep['seeds'][0]}: {w.distance:.0f} m"))
    if tensorboard:
        try:
            from torch.utils.tensorboard import SummaryWriter

            wr = SummaryWriter(str(out / "tensorboard"))
            for i, r in enumerate(rep["per_seed"]):
                for name, m in r["methods"].items():
                    for p, v in m["steps"].items():
                        wr.add_scalar(f"localize/{name}/{p}", v, i)
                wr.add_scalar("localize/beacon_recall_covered", r["recall"]["recall_covered"], i)
            for key in ("cdf_png", "trajectory_png"):
                if key in files:
                    from PIL import Image

                    wr.add_image(f"localize/{key}", np.asarray(Image.open(files[key]).convert("RGB")), 0,
                                 dataformats="HWC")
            wr.close()
            files["tensorboard"] = str(out / "tensorboard")
        except Exception as exc:  # a convenience; never fail a run for it
            print(f"[warn] TensorBoard logging skipped: {exc}")
    jsonable = {k: v for k, v in rep.items() if not k.startswith("_") and k != "pooled_step_errors"}
    jsonable["table"] = table
    jsonable["files"] = files
    atomic_write_json(out / "localize.json", jsonable)
    atomic_write_text(out / "localize.md", table + "\n")
    return files
