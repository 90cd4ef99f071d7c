"""Hydra callbacks.

:class:`CombineResults` runs after every job of a multirun (``-m``) and gathers each finished job's
``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``) into one
``combined.json`` and one markdown table ``combined.md`` in the sweep directory -- e.g. the
paper's comparison of five backbones as one table.
"""
from __future__ import annotations

import atexit
import contextlib
import io
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from hydra.core.utils import JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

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
    """A multirun's jobs' records (:meth:`rows`: each job's first of :attr:`names`) -> ``combined.json`` and
    the markdown table (:meth:`table`) ``combined.md`` in the sweep directory, printed at the end.
    Subclasses say which records and which table.

    Both files are rewritten after every job (:meth:`on_job_end`), so a sweep that a later job stops
    (Hydra runs no further batch after a failed job and skips ``on_multirun_end``), or a kill, leaves the
    table of the jobs finished so far. A failed job is named in a warning when it ends and again with the
    table at the end of the sweep -- printed at exit when Hydra ends the sweep on the failure.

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
        self._failed: list[str] = []          # the failed jobs (their folder names), in job order
        self._last: tuple[str, str] | None = None  # the last rewrite's (warnings, summary) for the exit
        self._at_exit = False                 # the end-of-sweep summary is registered to print at exit
        self._summarised = False              # ... or was printed (on_multirun_end)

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

    def _combine(self, sweep_dir: Path) -> str | None:
        """Rewrite combined.json / combined.md of this multirun's finished jobs; returns the summary to
        print (None: no job wrote its records, nothing written). The rows' warnings go to stderr."""
        rows = self.rows(sweep_dir, *self._this_runs(sweep_dir))
        failed = (f"[warn] multirun: {len(self._failed)} job(s) failed ({', '.join(self._failed)}); "
                  f"left out of combined.md\n") if self._failed else ""
        if not rows:
            print(f"{failed}[warn] multirun: no job in {sweep_dir} wrote its {self.what}; no combined.md written",
                  file=sys.stderr)
            return None
        atomic_write_json(sweep_dir / "combined.json", rows)
        table = self.table(rows)
        atomic_write_text(sweep_dir / "combined.md", table + "\n")
        if failed:
            print(failed, end="", file=sys.stderr)
        return f"\nCombined {self.what} of {len(rows)} jobs ({sweep_dir / 'combined.md'}):\n{table}"

    def on_job_end(self, config: DictConfig, job_return: Any = None, **kwargs: Any) -> None:
        """After each job of a multirun: a failed one named (stderr), combined.* rewritten (the rows'
        warnings are kept for the end of the sweep, not printed after every job)."""
        hc = config.get("hydra") if isinstance(config, DictConfig) else None
        mode = OmegaConf.select(hc, "mode") if hc is not None else None
        if getattr(mode, "name", mode) != RunMode.MULTIRUN.name:  # a single run: no sweep to combine
            return
        sweep_dir = Path(str(hc.sweep.dir))
        if job_return is not None and getattr(job_return, "status", None) == JobStatus.FAILED:
            out = OmegaConf.select(hc, "runtime.output_dir", default=None)
            name = (os.path.relpath(os.path.abspath(str(out)), os.path.abspath(sweep_dir)) if out
                    else f"#{OmegaConf.select(hc, 'job.num', default='?')}")
            self._failed.append(name)
            print(f"[warn] multirun job {name} failed; left out of combined.md", file=sys.stderr)
            if not self._at_exit:  # Hydra ends the sweep on this failure: on_multirun_end will not run
                self._at_exit = True
                atexit.register(self._summary_at_exit)
        if not sweep_dir.is_dir():
            return
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            summary = self._combine(sweep_dir)
        self._last = (err.getvalue(), summary or "")

    def _summary_at_exit(self) -> None:
        if self._summarised or self._last is None:
            return
        self._summarised = True
        warnings, summary = self._last
        sys.stderr.write(warnings)
        sys.stderr.flush()
        if summary:
            print(summary, flush=True)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._summarised = True
        sweep_dir = Path(config.hydra.sweep.dir)
        if not sweep_dir.is_dir():
            return
        summary = self._combine(sweep_dir)
        if summary:
            print(summary)


class CombineResults(CombineJobs):
    """Each job's ``results.json`` (``src.evaluate``) or ``metrics.json`` (``src.train``)."""

    def table(self, rows: list[dict[str, Any]]) -> str:
        return combined_table(rows)
