"""Hydra callbacks.

:class:`CombineResults` runs at the end of a multirun (``-m``) and gathers each job's
``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``) into one
``combined.json`` and one markdown table ``combined.md`` in the sweep directory -- e.g. the
paper's comparison of five backbones as one table.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from src.utils.io import atomic_write_json, atomic_write_text

RECALL_KEYS = ("R@1", "R@5", "R@10", "R@20", "R@25")


RESULT_FILES = ("results.json", "metrics.json")


def _job_num(rel: Path) -> tuple[int, str]:
    head = rel.parts[0].split("_", 1)[0] if rel.parts else ""
    return (int(head) if head.isdigit() else 1 << 30, rel.as_posix())


def job_dirs(sweep_dir: Path) -> list[Path]:
    """The job folders of a sweep, in job order.

    A job folder is one holding Hydra's ``.hydra/`` record, at any depth: a path-valued override
    in ``hydra.job.override_dirname`` (``data.root=/abs/path``) nests the folder. Without ``.hydra``
    folders (``hydra.output_subdir=null``) the direct sub-folders are the jobs. The folders inside a
    job (e.g. its pretraining stage's ``pretrain/``) are not jobs.
    """
    sweep_dir = Path(sweep_dir)
    marked = sorted({p.parent for p in sweep_dir.rglob(".hydra") if p.is_dir() and p.parent != sweep_dir})
    jobs = [d for d in marked if not any(o != d and o in d.parents for o in marked)]
    if not jobs:
        jobs = [p for p in sweep_dir.iterdir() if p.is_dir() and not p.name.startswith(".")]
    return sorted(jobs, key=lambda d: _job_num(d.relative_to(sweep_dir)))


def _rows(sweep_dir: Path, names: tuple[str, ...] = RESULT_FILES) -> list[dict[str, Any]]:
    """Each job's first of ``names`` (``results.json``, else ``metrics.json``); a job without one, or
    with an unreadable one, is named in a warning (stderr) and left out."""
    rows = []
    for job_dir in job_dirs(sweep_dir):
        rel = job_dir.relative_to(sweep_dir).as_posix()
        found = next((job_dir / n for n in names if (job_dir / n).is_file()), None)
        if found is None:
            print(f"[warn] multirun job {rel}: no {' or '.join(names)} (failed or interrupted?); "
                  "left out of combined.md", file=sys.stderr)
            continue
        try:
            data = json.loads(found.read_text())
        except json.JSONDecodeError:
            print(f"[warn] multirun job {rel}: {found.name} is not valid JSON; left out of combined.md",
                  file=sys.stderr)
            continue
        if not isinstance(data, dict):
            print(f"[warn] multirun job {rel}: {found.name} is not a JSON object; left out of combined.md",
                  file=sys.stderr)
            continue
        data["job"] = rel
        rows.append(data)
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
            print(f"[warn] multirun: no job in {sweep_dir} wrote its {self.what}; no combined.md written",
                  file=sys.stderr)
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
