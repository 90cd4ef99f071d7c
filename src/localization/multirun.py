"""Hydra callback: a ``python -m src.localize -m ...`` multirun -> one combined table.

Each job writes its report into its folder -- ``localize.json`` (simulated walks), ``ablation.json``
(semi-real ablation of one recording), ``ablation_all.json`` (of a folder of recordings),
``measured.json`` (``candidates=measured``) or ``recorded.json`` (a real walk with photos); at the end
of the multirun this gathers them into ``combined.json`` and ``combined.md`` in the sweep directory (as
:class:`src.utils.hydra_callbacks.CombineResults` does for training / evaluation), one row per job of
the main figures: the p75 of MDR-PDR, PDR-VPR without GES and with GES and the extended filters -- how
VPR quality turns into metres -- with, for the walks, the VPR recall at the beacons.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from src.utils.hydra_callbacks import CombineJobs, job_rows

#: the methods a combined table shows (each where some job has it), in this order; the simulated walks'
#: rows leave PDR out (their table always did), the semi-real ones show it (the default fusion's check
#: is against the better pure PDR)
COLUMNS = ("PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", "PDR-VPR (EKF)", "PDR-VPR (PF)",
           "PDR-VPR (EKF + RTS, offline)")
WALK_COLUMNS = COLUMNS[1:7]

#: each mode's report: simulated walks, semi-real (one log, a folder), measured candidates, photos
NAMES = ("localize.json", "ablation.json", "ablation_all.json", "measured.json", "recorded.json")


def expected_report(job_dir: Path) -> str:
    """The report the job's mode writes, from its ``.hydra/config.yaml`` (:func:`src.localization.cli.mode_of`,
    what :func:`src.localize.localize` dispatches on); ``localize.json`` when that cannot be told."""
    try:
        cfg = OmegaConf.to_container(OmegaConf.load(Path(job_dir) / ".hydra" / "config.yaml"), resolve=False)
    except Exception:  # noqa: BLE001 - no or an unreadable record: the default mode
        return NAMES[0]
    if not isinstance(cfg, dict):
        return NAMES[0]
    from src.localization.cli import mode_of

    mode = mode_of(cfg)
    if mode == "semireal":
        return "ablation_all.json" if Path(str(cfg["recording"])).expanduser().is_dir() else "ablation.json"
    return {"recorded": "recorded.json", "measured": "measured.json"}.get(mode, "localize.json")


def rows(sweep_dir: Path, jobs: list[Path] | None = None, stale: frozenset[Path] = frozenset()) -> list[dict[str, Any]]:
    """Each job's report (the first of :data:`NAMES` it wrote, the one its mode writes first), in job
    order (:func:`src.utils.hydra_callbacks.job_rows`: a job without one -- named by its mode, e.g. ``no
    ablation.json`` -- or with an unreadable or non-object one, is named in a warning and left out)."""
    from src.utils.hydra_callbacks import job_dirs

    sweep_dir = Path(sweep_dir)
    out: list[dict[str, Any]] = []
    for job in job_dirs(sweep_dir) if jobs is None else jobs:
        have = [n for n in NAMES if (job / n).is_file() and job / n not in stale]
        exp = expected_report(job)
        name = exp if exp in have or not have else have[0]
        for r in job_rows(sweep_dir, (name,), [job], stale):
            r.pop("trajectories", None)   # recorded.json: every method's whole track
            r.pop("photos_detail", None)
            out.append(r)
    return out


def _fmt(v: Any, spec: str, scale: float = 1.0) -> str | None:
    """``v`` formatted; None for a missing, ``null`` (a NaN as the JSON writers store it) or non-finite one."""
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return format(scale * v, spec)


def _p_key(p: Any) -> str | None:
    try:
        return f"{float(p):g}"
    except (TypeError, ValueError):
        return None


def _kind(r: dict[str, Any]) -> str:
    if isinstance(r.get("main"), dict):
        return "semireal"
    if isinstance(r.get("mean"), dict) and "folder" in r:
        return "semireal_folder"
    if "recall_at_1_25m" in r or ("model" in r and isinstance(r.get("logs"), dict)):
        return "measured"
    if "photos" in r and "database" in r:
        return "recorded"
    return "walks"


def figures(r: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """``{method: (p75 mean, p75 std or None where the report has none)}`` of one job's report."""
    kind = _kind(r)
    if kind == "walks":
        m = r.get("methods") or {}
        return {c: ((m[c] or {}).get("steps_p75_mean"), (m[c] or {}).get("steps_p75_std", None))
                for c in WALK_COLUMNS if c in m}
    if kind == "semireal":
        m = r["main"].get("methods") or {}
        return {c: ((m[c] or {}).get("p75_mean"), (m[c] or {}).get("p75_std")) for c in COLUMNS if c in m}
    if kind == "semireal_folder":   # means over the logs at the run's p
        p = _p_key((r.get("sim") or {}).get("p"))
        m = r["mean"].get(p) if p in r["mean"] else next(iter(r["mean"].values()), {})
        return {c: ((m or {}).get(c), None) for c in COLUMNS if c in (m or {})}
    m = r.get("methods") or {}
    key = "p75_mean" if kind == "measured" else "p75_m"   # recorded.json: only with recorded.truth
    return {c: ((m[c] or {}).get(key), None) for c in COLUMNS if c in m and key in (m[c] or {})}


def _vpr_and_place(r: dict[str, Any]) -> tuple[str, str]:
    kind = _kind(r)
    if kind == "walks":
        return (str(r.get("vpr", "?")) + (f" ({Path(r['ckpt_path']).name})" if r.get("ckpt_path") else ""),
                str(r.get("condition", "?")))
    if kind == "semireal":
        return f"simulated (p = {_p_key(r['main'].get('p'))})", str(r.get("name") or Path(str(r.get("recording"))).name)
    if kind == "semireal_folder":
        return (f"simulated (p = {_p_key((r.get('sim') or {}).get('p'))})",
                f"{Path(str(r.get('folder'))).name} ({len(r.get('logs') or {})} logs)")
    place = Path(str(r.get("recording"))).name
    if kind == "measured":
        model = Path(str(r["model"])).name if r.get("model") else "saved list"
        n = len(r.get("logs") or {})
        return f"measured ({model})", place + (f" ({n} logs)" if n > 1 else "")
    return "photos", place


def _improvement(r: dict[str, Any], figs: dict[str, tuple[Any, Any]]) -> str | None:
    if _kind(r) == "walks":
        return _fmt((r.get("p75_improvement_ges_over_mdr_pct") or {}).get("mean"), "+.1f")
    ges, mdr = (figs.get(c, (None, None))[0] for c in ("PDR-VPR (GES)", "MDR-PDR"))   # from the mean p75s
    if _fmt(ges, "g") is None or _fmt(mdr, "g") is None or mdr == 0:
        return None
    return _fmt(100.0 * (1.0 - ges / mdr), "+.1f")


def combined_table(rs: list[dict[str, Any]]) -> str:
    """One line per job; ``-`` where a job has no such figure (or it is null / NaN). The semi-real jobs'
    GES vs MDR-PDR is taken from their mean p75s; they have no beacon recall (``-``)."""
    figs = [figures(r) for r in rs]
    cols = [c for c in COLUMNS if any(c in f for f in figs)]
    place = "condition" if all(_kind(r) == "walks" for r in rs) else "condition / recording"
    lines = [f"| job | VPR | {place} | beacon R@1 (covered) | " + " | ".join(f"{c} p75 (m)" for c in cols)
             + " | GES vs MDR-PDR p75 |", "|---|---|---|---|" + "---|" * len(cols) + "---|"]
    for r, f in zip(rs, figs):
        walks = _kind(r) == "walks"
        with_std = _kind(r) in ("walks", "semireal")   # mean ± std over seeds; the others report a mean only
        cells = []
        for c in cols:
            mean, std = (_fmt(v, ".2f") for v in f.get(c, (None, None)))
            cells.append("-" if mean is None else f"{mean} ± {std or '-'}" if with_std else mean)
        imp = _improvement(r, f)
        rec = _fmt(r.get("beacon_recall_covered"), ".1f", 100.0) if walks else None
        vpr, where = _vpr_and_place(r)
        lines.append(f"| {r['job']} | {vpr} | {where} | {'-' if rec is None else rec + ' %'} | "
                     + " | ".join(cells) + f" | {'-' if imp is None else imp + ' %'} |")
    return "\n".join(lines)


class CombineLocalize(CombineJobs):
    what = "localisation results"
    names = NAMES

    def rows(self, sweep_dir: Path, jobs: list[Path] | None = None,
             stale: frozenset[Path] = frozenset()) -> list[dict[str, Any]]:
        return rows(sweep_dir, jobs, stale)

    def table(self, rs: list[dict[str, Any]]) -> str:
        return combined_table(rs)
