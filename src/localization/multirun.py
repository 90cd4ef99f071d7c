"""Hydra callback: a ``python -m src.localize -m ...`` multirun -> one combined table.

Each job writes ``localize.json`` into its folder; at the end of the multirun this gathers them
into ``combined.json`` and ``combined.md`` in the sweep directory (as :class:`src.utils.hydra_callbacks.CombineResults`
does for training / evaluation), one row per job: VPR recall at the beacons and the p75 of
MDR-PDR, PDR-VPR without GES and with GES -- how VPR quality turns into metres.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from src.utils.hydra_callbacks import CombineJobs

COLUMNS = ("MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", "PDR-VPR (EKF)")


def rows(sweep_dir: Path) -> list[dict[str, Any]]:
    out = []
    sweep_dir = Path(sweep_dir)
    # job folders are named after the overrides; a path-valued override nests them, so search
    for f in sorted(sweep_dir.rglob("localize.json"), key=lambda p: int(p.relative_to(sweep_dir).parts[0].split("_")[0])
                    if p.relative_to(sweep_dir).parts[0].split("_")[0].isdigit() else 0):
        try:
            d = json.loads(f.read_text())
        except json.JSONDecodeError:
            continue
        d["job"] = f.relative_to(sweep_dir).parts[0]
        out.append(d)
    return out


def combined_table(rs: list[dict[str, Any]]) -> str:
    cols = [c for c in COLUMNS if any(c in r.get("methods", {}) for r in rs)]
    lines = ["| job | VPR | condition | beacon R@1 (covered) | " + " | ".join(f"{c} p75 (m)" for c in cols)
             + " | GES vs MDR-PDR p75 |", "|---|---|---|---|" + "---|" * len(cols) + "---|"]
    for r in rs:
        m = r.get("methods", {})
        cells = [f"{m[c]['steps_p75_mean']:.2f} ± {m[c]['steps_p75_std']:.2f}" if c in m else "-" for c in cols]
        imp = r.get("p75_improvement_ges_over_mdr_pct") or {}
        vpr = r.get("vpr", "?") + (f" ({Path(r['ckpt_path']).name})" if r.get("ckpt_path") else "")
        lines.append(f"| {r['job']} | {vpr} | {r.get('condition', '?')} | {100 * r.get('beacon_recall_covered', 0):.1f} % | "
                     + " | ".join(cells) + f" | {imp.get('mean', float('nan')):+.1f} % |")
    return "\n".join(lines)


class CombineLocalize(CombineJobs):
    what = "localisation results"

    def rows(self, sweep_dir: Path) -> list[dict[str, Any]]:
        return rows(sweep_dir)

    def table(self, rs: list[dict[str, Any]]) -> str:
        return combined_table(rs)
