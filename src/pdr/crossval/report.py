"""The tables of ``python -m src.pdr.crossval`` (single-level and nested leave-one-route-out)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from src.pdr.config import PDRConfig
from src.pdr.crossval import (GRIDS, NestedResult, _load_folder, choose_nested_on_all, choose_on_all, crossvalidate,
                              nested_crossvalidate, require_ground_truth, require_routes, score_matrix)
from src.pdr.evaluate import evaluate_pdr
from src.pdr.phone import run_phone_pdr

__all__ = ["single_level", "nested", "same_filter_without_mdr"]


def _opt(a: Any, key: str) -> Any:
    """An optional setting of ``a`` (a DictConfig or a plain namespace), None when absent."""
    return a.get(key) if hasattr(a, "get") else getattr(a, key, None)


def _cell(v: float) -> str:
    """One table cell: ``-`` for a log without the figure (no phone orientation)."""
    return f"{v:.2f}" if np.isfinite(v) else "-"


def _mean_cell(x: np.ndarray) -> str:
    """The mean row's cell: the mean over the logs that have the figure, and when that is not all of
    them, over how many (``"5.81 (2 of 3 files)"``), so a partial mean is never read as a full one."""
    ok = np.isfinite(x)
    if not ok.any():
        return "-"
    m = f"{np.mean(x[ok]):.2f}"
    return m if ok.all() else f"{m} ({int(ok.sum())} of {x.size} files)"


def _phone_p75(recs: list, base: PDRConfig) -> np.ndarray:
    """p75 of the phone's own orientation per log; NaN for a log without one."""
    return np.array([evaluate_pdr(run_phone_pdr(r, base), r)["p75_error_m"]
                     if r.phone_orientation is not None else np.nan for r in recs])


def _load_checked(a: Any, routes: int, what: str) -> list:
    """The recordings of ``a.folder``, each with ground-truth points, from at least ``routes`` routes
    (one-line :class:`DataError` naming the file / the routes found otherwise), before any scoring."""
    recs = _load_folder(Path(a.folder))
    require_ground_truth(recs)
    require_routes([r.name for r in recs], routes, what, a.folder)
    return recs


def _base(a: Any) -> PDRConfig:
    """The configuration every candidate overrides: absolute heading, the venue's declination and
    building axis (``hde_axis``, read by the HDE candidates only)."""
    axis = _opt(a, "hde_axis")
    return PDRConfig(heading_mode="absolute", declination_deg=a.declination,
                     hde_axis_deg=None if axis is None else float(axis))


def single_level(a: Any) -> dict[str, Any]:
    """Single-level leave-one-route-out of ``a.grid`` (``a``: folder, grid, declination, limit, out); prints the table."""
    recs = _load_checked(a, 2, "leave-one-route-out cross-validation")
    names = [r.name for r in recs]
    base = _base(a)
    cands = GRIDS[a.grid][: a.limit or None]
    m = score_matrix(recs, cands, base)
    cv = crossvalidate(m, names, cands)
    best = choose_on_all(m, cands)
    ref = {"PDR without MDR (Madgwick, pdr=madgwick_no_mdr)": {"mdr_mode": "band", "use_mdr": False},
           "PDR without MDR (same filter, pdr=no_mdr)": {**best, "use_mdr": False},
           "previous default (pdr=band)": {"mdr_mode": "band", "mdr_hold_s": 2.0, "gyro_bias_tau_s": 0.0,
                                            "step_rel_threshold": 0.0}}
    cols = {k: score_matrix(recs, [v], base)[0] for k, v in ref.items()}
    cols["phone's own orientation"] = _phone_p75(recs, base)
    cols[f"chosen on all logs (grid={a.grid})"] = m[cands.index(best)]
    cols[f"leave-one-route-out (grid={a.grid})"] = cv.p75
    heads = list(cols)
    print("| log | route | " + " | ".join(f"{h} p75 (m)" for h in heads) + " |")
    print("|---|---|" + "---:|" * len(heads))
    for i, n in enumerate(names):
        print(f"| {n} | {cv.routes[i]} | " + " | ".join(_cell(cols[h][i]) for h in heads) + " |")
    print("| **mean** | | " + " | ".join(_mean_cell(cols[h]) for h in heads) + " |")
    nomdr = cols[heads[0]]
    print(f"\nchosen on all {len(names)} logs (-> conf/pdr/default.yaml): {best}")
    print(f"leave-one-route-out / PDR without MDR (Madgwick) mean p75 = {cv.mean / np.mean(nomdr):.2f}; worst log "
          f"{np.max(cv.p75 - nomdr):+.2f} m; per-fold choices:")
    for r, c in dict.fromkeys((cv.routes[i], str(cv.chosen[i])) for i in range(len(names))):
        print(f"  {r}: {c}")
    if a.out:
        from src.utils.io import atomic_write_json

        atomic_write_json(a.out, {"names": names, "routes": cv.routes,
                                  "p75": {h: [v if np.isfinite(v) else None for v in cols[h].tolist()] for h in heads},
                                  "chosen": cv.chosen, "chosen_on_all": best, "candidates": cands})
    return {"mean": cv.mean, "chosen_on_all": best}


def nested(a: Any) -> dict[str, Any]:
    """Nested leave-one-route-out (MDR grid ``a.grid``, ``mdr`` meaning ``nested_mdr``) against PDR without MDR."""
    grid = "nested_mdr" if a.grid == "mdr" else a.grid
    recs = _load_checked(a, 3, "nested leave-one-route-out cross-validation")
    names = [r.name for r in recs]
    base = _base(a)
    nomdr_grid = "nested_nomdr_hde" if grid.endswith("_hde") else "nested_nomdr"  # HDE on both sides or neither
    res: dict[str, NestedResult] = {}
    on_all: dict[str, tuple[str, dict[str, Any]]] = {}
    max_worse = _opt(a, "max_worse")
    mats: dict[str, np.ndarray] = {}
    for label, g in (("PDR without MDR", nomdr_grid), ("MDR-PDR", grid)):
        cands = GRIDS[g][: a.limit or None]
        m = mats[label] = score_matrix(recs, cands, base)
        # max_worse: the MDR parameters must stay within max_worse m of PDR without MDR on every training log
        ref = mats["PDR without MDR"] if (label == "MDR-PDR" and max_worse is not None) else None
        res[label] = nested_crossvalidate(m, names, cands, ref=ref, max_worse=max_worse)
        on_all[label] = choose_nested_on_all(m, names, cands, ref=ref, max_worse=max_worse)
    res = {k: res[k] for k in ("MDR-PDR", "PDR without MDR")}
    phone = _phone_p75(recs, base)
    mdr, nom = res["MDR-PDR"], res["PDR without MDR"]
    same = same_filter_without_mdr(recs, mdr.chosen, base)
    print(f"nested leave-one-route-out, MDR grid {grid!r} ({len(GRIDS[grid])} candidates), "
          f"no-MDR grid {nomdr_grid!r} ({len(GRIDS[nomdr_grid])})"
          + ("" if max_worse is None else f"; MDR parameters within {max_worse:g} m of no MDR on every training log"))
    print("| log | route | MDR-PDR p75 (m) | family chosen | PDR without MDR p75 (m) | family chosen | "
          "MDR - no MDR (m) | the same filter, MDR off p75 (m) | phone p75 (m) |")
    print("|---|---|---:|---|---:|---|---:|---:|---:|")
    for i, n in enumerate(names):
        print(f"| {n} | {mdr.routes[i]} | {mdr.p75[i]:.2f} | {mdr.family[i]} | {nom.p75[i]:.2f} | {nom.family[i]} | "
              f"{mdr.p75[i] - nom.p75[i]:+.2f} | {same[i]:.2f} | {_cell(phone[i])} |")
    print(f"| **mean** | | {mdr.mean:.2f} | | {nom.mean:.2f} | | {mdr.mean - nom.mean:+.2f} | {np.mean(same):.2f} | "
          f"{_mean_cell(phone)} |")
    print(f"\nnested MDR-PDR / nested PDR without MDR mean p75 = {mdr.mean / nom.mean:.2f}; worst log "
          f"{np.max(mdr.p75 - nom.p75):+.2f} m")
    print(f"nested MDR-PDR / the same filter with MDR off (each fold's choice, use_mdr=false: the paper's ablation) "
          f"= {mdr.mean / np.mean(same):.2f}; worst log {np.max(mdr.p75 - same):+.2f} m")
    for label, (fam, ov) in on_all.items():
        print(f"{label}, the same procedure on all {len(names)} logs (-> its preset): {fam} {ov}")
    for label, r in res.items():
        print(f"{label}: per-fold choices")
        for route in dict.fromkeys(r.routes):
            i = r.routes.index(route)
            inner = ", ".join(f"{f} {v:.2f}" for f, v in sorted(r.inner[route].items(), key=lambda kv: kv[1]))
            print(f"  {route}: {r.family[i]} {r.chosen[i]}  (inner: {inner})")
    if a.out:
        from src.utils.io import atomic_write_json

        atomic_write_json(a.out, {"names": names, "routes": mdr.routes,
                                  "phone": [v if np.isfinite(v) else None for v in phone.tolist()],
                                  "same_filter_mdr_off": same.tolist(),
                                  **{k: {"p75": v.p75.tolist(), "family": v.family, "chosen": v.chosen,
                                         "inner": v.inner, "chosen_on_all": on_all[k]} for k, v in res.items()}})
    return {"mdr_mean": mdr.mean, "nomdr_mean": nom.mean, "same_filter_mdr_off_mean": float(np.mean(same))}


def same_filter_without_mdr(recs: list, chosen: list[dict[str, Any]], base: PDRConfig) -> np.ndarray:
    """p75 of each log with its fold's MDR choice and ``use_mdr=False``: the same filter and stages, every
    magnetometer sample at the filter's base weight (the paper's ablation; the nested no-MDR column is a
    separately chosen filter). One filter run per log."""
    out = np.empty(len(recs))
    for i, r in enumerate(recs):
        out[i] = score_matrix([r], [{**chosen[i], "use_mdr": False}], base)[0, 0]
    return out
