"""Hydra callbacks.

:class:`CombineResults` runs at the end of a multirun (``-m``) and gathers each job's
``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``) into one
``combined.json`` and one markdown table ``combined.md`` in the sweep directory -- e.g. the
paper's comparison of five backbones as one table.
"""
from __future__ import annotations

import contextlib
import json
import math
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


def _stamps(job_dir: Path, names: tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """What a job rewrites in its folder: Hydra's ``.hydra/config.yaml`` (when it starts) and its result
    files ``names`` (when it ends) -> ``(mtime_ns, inode)`` of each that exists."""
    out = {}
    for rel in (".hydra/config.yaml", *names):
        with contextlib.suppress(OSError):
            st = (job_dir / rel).stat()
            out[rel] = (st.st_mtime_ns, st.st_ino)
    return out


def job_rows(sweep_dir: Path, names: tuple[str, ...] = RESULT_FILES, jobs: list[Path] | None = None,
             stale: frozenset[Path] = frozenset()) -> list[dict[str, Any]]:
    """Each job's first of ``names`` (``results.json``, else ``metrics.json``); a job without one, or
    with an unreadable one, is named in a warning (stderr) and left out. ``jobs``: the job folders
    (default :func:`job_dirs`); ``stale``: result files an earlier multirun into the same folder left,
    not this multirun's (:class:`CombineJobs`)."""
    rows = []
    for job_dir in job_dirs(sweep_dir) if jobs is None else jobs:
        rel = job_dir.relative_to(sweep_dir).as_posix()
        found = next((job_dir / n for n in names if (job_dir / n).is_file() and job_dir / n not in stale), None)
        if found is None:
            old = [n for n in names if job_dir / n in stale]
            print(f"[warn] multirun job {rel}: no {' or '.join(names)} (failed or interrupted?)"
                  + (f"; the {old[0]} there is an earlier multirun's" if old else "")
                  + "; left out of combined.md", file=sys.stderr)
            continue
        try:
            data = json.loads(found.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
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


def _number(v: Any) -> float | None:
    """A recall figure as a float; None for ``null`` (how the JSON writers store NaN) or a non-finite one."""
    if v is None or isinstance(v, bool):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _recall_of(row: dict[str, Any]) -> dict[str, float | None]:
    if "recall" in row:  # evaluation results
        return {k: _number(v) for k, v in (row["recall"] or {}).items()}
    m = row.get("metrics") or {}
    return {k.split("/", 1)[1]: _number(v) for k, v in m.items() if k.startswith("test/R@")}


def combined_table(rows: list[dict[str, Any]]) -> str:
    """One line per job; ``-`` where a job has no such figure (or it is null / NaN: not scored)."""
    keys = [k for k in RECALL_KEYS if any(k in _recall_of(r) for r in rows)]
    # src.evaluate -m ckpt_path=A,B: the job names leave the (path-valued) checkpoint out, so the rows
    # would read alike; the checkpoint gets a column when the jobs' checkpoints differ
    ckpts = [r.get("checkpoint") for r in rows]
    ckpt_col = len({c for c in ckpts if c}) > 1
    head = ["job", "model", *(["checkpoint"] if ckpt_col else []), "data", *keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        rec = _recall_of(r)
        model = r.get("model") or r.get("backbone", "?")
        cells = [str(r["job"]), str(model), *([str(r.get("checkpoint") or "-")] if ckpt_col else []),
                 str(r.get("data", "?")), *(f"{rec[k]:.1f}" if rec.get(k) is not None else "-" for k in keys)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


class CombineJobs(Callback):
    """End of a multirun: the jobs' records (:meth:`rows`: each job's first of :attr:`names`) ->
    ``combined.json`` and the markdown table (:meth:`table`) ``combined.md`` in the sweep directory,
    printed too. Subclasses say which records and which table.

    Only this multirun's jobs: a rerun into the same ``hydra.sweep.dir`` leaves the earlier run's job
    folders there. :meth:`on_multirun_start` notes every job folder already present with its
    ``.hydra/config.yaml`` and result files (modification time and inode, no clock compared); at the
    end a folder none of this multirun's jobs started in (all unchanged) is left out with a warning,
    and so is a result file a job of this run did not rewrite (it failed in a reused folder).
    """

    what = "results"
    names: tuple[str, ...] = RESULT_FILES

    def __init__(self) -> None:
        self._before: dict[Path, dict[str, tuple[int, int]]] | None = None  # None: no on_multirun_start

    def rows(self, sweep_dir: Path, jobs: list[Path] | None = None,
             stale: frozenset[Path] = frozenset()) -> list[dict[str, Any]]:
        return job_rows(sweep_dir, self.names, jobs, stale)

    def table(self, rows: list[dict[str, Any]]) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        self._before = ({d: _stamps(d, self.names) for d in job_dirs(sweep_dir)} if sweep_dir.is_dir() else {})

    def _this_runs(self, sweep_dir: Path) -> tuple[list[Path], frozenset[Path]]:
        """This multirun's job folders and the stale result files in them (see the class docstring)."""
        jobs = job_dirs(sweep_dir)
        if self._before is None:
            return jobs, frozenset()
        mine, left, stale = [], [], set()
        for d in jobs:
            old = self._before.get(d)
            if old is None:
                mine.append(d)
                continue
            now = _stamps(d, self.names)
            if now == old:
                left.append(d.relative_to(sweep_dir).as_posix())
                continue
            mine.append(d)
            stale.update(d / n for n in self.names if n in old and now.get(n) == old[n])
        if left:
            print(f"[warn] multirun: {len(left)} job folder(s) in {sweep_dir} are from an earlier multirun into "
                  f"the same folder, not this one's ({', '.join(left)}); left out of combined.md", file=sys.stderr)
        return mine, frozenset(stale)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        if not sweep_dir.is_dir():
            return
        rows = self.rows(sweep_dir, *self._this_runs(sweep_dir))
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

    def table(self, rows: list[dict[str, Any]]) -> str:
        return combined_table(rows)
