"""Hydra callbacks.

:class:`CombineResults` runs at the end of a multirun (``-m``) and gathers each job's
``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``) into one
``combined.json`` and one markdown table ``combined.md`` in the sweep directory -- e.g. the
paper's comparison of five backbones as one table.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from src.utils.io import atomic_write_json, atomic_write_text

RECALL_KEYS = ("R@1", "R@5", "R@10", "R@20", "R@25")


def _rows(sweep_dir: Path) -> list[dict[str, Any]]:
    rows = []
    for job_dir in sorted(p for p in sweep_dir.iterdir() if p.is_dir()):
        for name in ("results.json", "metrics.json"):
            f = job_dir / name
            if f.is_file():
                try:
                    data = json.loads(f.read_text())
                except json.JSONDecodeError:
                    continue
                data["job"] = job_dir.name
                rows.append(data)
                break
    return rows


def _recall_of(row: dict[str, Any]) -> dict[str, float]:
    if "recall" in row:  # evaluation results
        return {k: float(v) for k, v in row["recall"].items()}
    m = row.get("metrics", {})
    return {k.split("/", 1)[1]: float(v) for k, v in m.items() if k.startswith("test/R@")}


def combined_table(rows: list[dict[str, Any]]) -> str:
    keys = [k for k in RECALL_KEYS if any(k in _recall_of(r) for r in rows)]
    lines = ["| " + " | ".join(["job", "model", "data", *keys]) + " |", "|" + "---|" * (3 + len(keys))]
    for r in rows:
        rec = _recall_of(r)
        model = r.get("model") or r.get("backbone", "?")
        cells = [str(r["job"]), str(model), str(r.get("data", "?")),
                 *(f"{rec[k]:.1f}" if k in rec else "-" for k in keys)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


class CombineJobs(Callback):
    """End of a multirun: the jobs' records (:meth:`rows`) -> ``combined.json`` and the markdown table
    (:meth:`table`) ``combined.md`` in the sweep directory, printed too. Subclasses say which records."""

    what = "results"

    def rows(self, sweep_dir: Path) -> list[dict[str, Any]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def table(self, rows: list[dict[str, Any]]) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        if not sweep_dir.is_dir():
            return
        rows = self.rows(sweep_dir)
        if not rows:
            return
        atomic_write_json(sweep_dir / "combined.json", rows)
        table = self.table(rows)
        atomic_write_text(sweep_dir / "combined.md", table + "\n")
        print(f"\nCombined {self.what} of {len(rows)} jobs ({sweep_dir / 'combined.md'}):\n{table}")


class CombineResults(CombineJobs):
    """Each job's ``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``)."""

    def rows(self, sweep_dir: Path) -> list[dict[str, Any]]:
        return _rows(sweep_dir)

    def table(self, rows: list[dict[str, Any]]) -> str:
        return combined_table(rows)
