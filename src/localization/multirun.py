"""Hydra callback: a ``python -m src.localize -m ...`` multirun -> one combined table.

Each job writes ``localize.json`` into its folder; at the end of the multirun this gathers them
into ``combined.json`` and ``combined.md`` in the sweep directory (as :class:`src.utils.hydra_callbacks.CombineResults`
does for training / evaluation), one row per job: VPR recall at the beacons and the p75 of
MDR-PDR, PDR-VPR without GES and with GES -- how VPR quality turns into metres.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from src.utils.hydra_callbacks import CombineJobs, job_rows

COLUMNS = ("MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", "PDR-VPR (EKF)")


NAMES = ("localize.json",)


def rows(sweep_dir: Path, jobs: list[Path] | None = None, stale: frozenset[Path] = frozenset()) -> list[dict[str, Any]]:
    """Each job's ``localize.json``, in job order (:func:`src.utils.hydra_callbacks.job_rows`: a job
    without one, or with an unreadable or non-object one, is named in a warning and left out)."""
    return job_rows(Path(sweep_dir), NAMES, jobs, stale)


def _fmt(v: Any, spec: str, scale: float = 1.0) -> str | None:
    """``v`` formatted; None for a missing, ``null`` (a NaN as the JSON writers store it) or non-finite one."""
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return format(scale * v, spec)


def combined_table(rs: list[dict[str, Any]]) -> str:
    """One line per job; ``-`` where a job has no such figure (or it is null / NaN)."""
    cols = [c for c in COLUMNS if any(c in (r.get("methods") or {}) for r in rs)]
    lines = ["| job | VPR | condition | beacon R@1 (covered) | " + " | ".join(f"{c} p75 (m)" for c in cols)
             + " | GES vs MDR-PDR p75 |", "|---|---|---|---|" + "---|" * len(cols) + "---|"]
    for r in rs:
        m = r.get("methods") or {}
        cells = []
        for c in cols:
            mean, std = (_fmt((m.get(c) or {}).get(f"steps_p75_{s}"), ".2f") for s in ("mean", "std"))
            cells.append("-" if mean is None else f"{mean} ± {std or '-'}")
        imp = _fmt((r.get("p75_improvement_ges_over_mdr_pct") or {}).get("mean"), "+.1f")
        rec = _fmt(r.get("beacon_recall_covered"), ".1f", 100.0)
        vpr = str(r.get("vpr", "?")) + (f" ({Path(r['ckpt_path']).name})" if r.get("ckpt_path") else "")
        lines.append(f"| {r['job']} | {vpr} | {r.get('condition', '?')} | {'-' if rec is None else rec + ' %'} | "
                     + " | ".join(cells) + f" | {'-' if imp is None else imp + ' %'} |")
    return "\n".join(lines)


class CombineLocalize(CombineJobs):
    what = "localisation results"
    names = NAMES

    def table(self, rs: list[dict[str, Any]]) -> str:
        return combined_table(rs)
