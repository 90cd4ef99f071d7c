"""Helpers shared by the command-line entry points."""
from __future__ import annotations

import errno
import functools
import os
import re
import sys
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from hydra.errors import CompactHydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue

from src.utils.errors import DataError


def example_value(key: str) -> str:
    """An example value of a mandatory config key for the "is required but not set" hint: a checkpoint for
    ``ckpt_path``, an IMU recording for ``recording``, an image folder for ``database`` / ``queries`` /
    ``photos``, a dataset folder for a ``root`` (``data.root``, ``places365_root``)."""
    last = key.rsplit(".", 1)[-1]
    if last == "ckpt_path" or last.endswith("ckpt"):
        return "/path/to/checkpoint.ckpt"
    if last == "recording":
        return "/path/to/recording.txt"
    if last in ("database", "queries", "photos"):
        return f"/path/to/{last}"
    if last.endswith("_csv"):
        return "/path/to/positions.csv"
    return "/path/to/dataset"


def cli_errors(fn: Callable) -> Callable:
    """Turn data/config errors into one clear line on stderr and exit code 2 (no traceback).

    A DataError raised in a DataLoader worker (``num_workers > 0``) reaches here re-raised by torch
    ("Caught DataError in DataLoader worker process N. Original Traceback ..."); the line printed is
    the original error's message.

    In one job of a multirun (``-m``) the exit is a :class:`JobInputError` instead: Hydra counts the job as
    failed and runs the next ones (a plain ``sys.exit`` would end the sweep); the sweep then ends non-zero
    (Hydra's exit code 1), naming the failed job's overrides and this line again.

    ``hydra.job.chdir=true`` is refused here, before the job (:func:`refuse_chdir`).

    An OSError that says a given path cannot be looked up at all -- a part over the file system's 255-byte
    name limit (ENAMETOOLONG), a symlink loop (ELOOP) -- is about the user's input wherever it comes up: it
    is the same one line, ``error: <path>: cannot use this path (<reason>)`` (:func:`_unusable_path_in`).
    The checks before any work say so themselves (:func:`src.utils.io.stat_path`); this is the net for a
    lookup that was not checked first."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any):
        started = time.time()
        try:
            refuse_chdir()
            return fn(*args, **kwargs)
        except DataError as exc:
            line = f"error: {_one_line(exc)}"
        except MissingMandatoryValue as exc:
            key = getattr(exc, "full_key", None) or str(exc)
            line = (f"error: config value '{key}' is required but not set; pass it on the command line, "
                    f"e.g. {key}={example_value(key)}")
        except Exception as exc:  # noqa: BLE001 - e.g. Hydra's InstantiationException around a DataError
            cause = _data_error_in(exc) or _unusable_path_in(exc)
            if cause is None:
                raise
            line = f"error: {_one_line(cause)}"
        print(line, file=sys.stderr)
        _drop_empty_run_dir(started)
        if _in_multirun():
            raise JobInputError(line)
        sys.exit(2)

    return wrapper


def refuse_chdir() -> None:
    """``hydra.job.chdir=true`` -> one DataError line. The configs resolve lazily, inside the job: ``${cwd:}``
    (``paths.root_dir``, conf/paths/default.yaml) would then be the run folder, so the city, the caches and the
    logs would move into it (a full re-render of the city) and every relative input path (``recording=``,
    ``folder=``, ...) would be read from there. The working directory goes back to the launch folder first, so
    that :func:`_drop_empty_run_dir` removes the run folder the refused job made. No-op outside a Hydra run."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return
    hc = HydraConfig.get()
    if not hc.job.get("chdir"):
        return
    if hc.runtime.get("cwd"):
        os.chdir(hc.runtime.cwd)
    raise DataError(None, "hydra.job.chdir=true is not supported: the project's paths (paths.root_dir, the city, "
                          "caches, logs) and relative inputs are read from the folder the command runs in; drop it "
                          "(the run's outputs go to its run folder, paths.output_dir, anyway)")


def _in_multirun() -> bool:
    from src.utils.validate import in_multirun

    return in_multirun()


class JobInputError(SystemExit, CompactHydraException):
    """Bad input in one job of a multirun: :func:`cli_errors`' exit (code 2) that is also an ``Exception``,
    so that Hydra's launcher records the job as failed and goes on with the sweep's next jobs (it lets a
    plain ``SystemExit`` end the whole sweep); a ``CompactHydraException``, so that Hydra, ending the sweep on
    it, prints ``str()`` -- the one-line ``error: ...`` message -- and no traceback."""

    def __init__(self, line: str):
        super().__init__(2)
        self.line = line

    def __str__(self) -> str:
        return self.line


_WORKER_PREFIX = "Caught DataError"  # torch.utils.data: "Caught DataError in DataLoader worker process 0. ..."


def _from_worker(exc: BaseException) -> bool:
    """A DataError that torch's DataLoader re-raised from a worker (as DataError or RuntimeError)."""
    return isinstance(exc, (DataError, RuntimeError)) and str(exc).startswith(_WORKER_PREFIX)


def _one_line(exc: BaseException) -> str:
    """The message to print: for a worker's error, the original DataError's (the traceback's last line)."""
    text = str(exc)
    if not _from_worker(exc):
        return text
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    last = lines[-1] if lines else text
    return re.sub(r"^(?:[\w.]+\.)?DataError: ", "", last)


def _in_chain(exc: BaseException | None,
              pick: Callable[[BaseException], BaseException | None]) -> BaseException | None:
    """The first ``pick(e)`` that is not None for ``exc`` and what it wraps (``__cause__`` / ``__context__``, at most
    10 deep); None otherwise."""
    seen = 0
    while exc is not None and seen < 10:
        found = pick(exc)
        if found is not None:
            return found
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return None


def _data_error_in(exc: BaseException) -> BaseException | None:
    """The DataError an exception wraps (``raise ... from``), if any; also a worker's re-raised one."""
    return _in_chain(exc, lambda e: e if isinstance(e, DataError) or _from_worker(e) else None)


#: lookup errors that say the path as given cannot be used at all (not "missing", not "no permission")
_PATH_ERRNOS = (errno.ENAMETOOLONG, errno.ELOOP)


def _unusable_path_in(exc: BaseException) -> BaseException | None:
    """An ENAMETOOLONG / ELOOP OSError naming a file, in ``exc`` or what it wraps, as the one-line DataError
    of :class:`src.utils.io.UnusablePathError`; None otherwise."""
    from src.utils.io import UnusablePathError

    return _in_chain(exc, lambda e: UnusablePathError.of(os.fsdecode(e.filename), e)
                     if isinstance(e, OSError) and e.errno in _PATH_ERRNOS and e.filename is not None else None)


# what a logger writes into the run folder (conf/logger/: TensorBoard events, the CSV logger's table, both
# loggers' hparams.yaml): a failed run that wrote only these wrote no result
_LOGGER_DIRS = ("tensorboard", "csv")
_LOGGER_FILE = re.compile(r"^(?:events\.out\.tfevents\..+|hparams\.yaml|metrics\.csv)$")


def _only_this_runs_logs(folder, since: float | None) -> bool:
    """``folder`` (a logger's) holds nothing but logger files, none older than this run (``since``, with
    a second's slack for the file system's clock): no checkpoint, no result, no earlier run's logs."""
    if since is None or folder.is_symlink() or not folder.is_dir():
        return False
    for p in folder.iterdir():
        if p.is_symlink() or not p.is_file() or not _LOGGER_FILE.match(p.name) or p.stat().st_mtime < since - 1.0:
            return False
    return True


def _drop_empty_run_dir(since: float | None = None) -> None:
    """A run that failed before writing anything leaves no folder holding only ``.hydra`` (and its log),
    nor one that holds besides them only a logger's output written since ``since`` (the failed run's
    start, ``time.time()``): TensorBoard events, the CSV logger's metrics, ``hparams.yaml``. A folder with
    anything else (checkpoints, metrics.json, backbone.pt, a pretraining stage's run) is kept."""
    import shutil
    from pathlib import Path

    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        out = Path(hc.runtime.output_dir)
        if Path(out).resolve() == Path.cwd().resolve():  # hydra.run.dir=. (complexity, export)
            return
        log_name = f"{hc.job.name}.log"
    except Exception:  # not inside a Hydra run
        return
    if out.is_dir() and all(p.name in (".hydra", log_name)
                            or (p.name in _LOGGER_DIRS and _only_this_runs_logs(p, since)) for p in out.iterdir()):
        shutil.rmtree(out, ignore_errors=True)


@contextmanager
def stage(name: str, timings: dict[str, float] | None = None, echo: bool = True) -> Iterator[None]:
    """Time a named stage; prints ``[stage] name ... 12.3 s`` and records it in ``timings``."""
    if echo:
        print(f"[stage] {name} ...", flush=True)
    t0 = time.perf_counter()
    yield
    dt = time.perf_counter() - t0
    if timings is not None:
        timings[name] = round(dt, 3)
    if echo:
        print(f"[stage] {name} done in {dt:.1f} s", flush=True)


def missing_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    """Dotted keys whose value is ``???`` (without resolving interpolations)."""
    out: list[str] = []
    for key in cfg.keys() if isinstance(cfg, DictConfig) else []:
        if OmegaConf.is_missing(cfg, key):
            out.append(f"{prefix}{key}")
            continue
        if OmegaConf.is_interpolation(cfg, key):
            continue
        node = cfg._get_node(key)
        if isinstance(node, DictConfig):
            out.extend(missing_keys(node, f"{prefix}{key}."))
    return sorted(out)


def require_values(cfg: DictConfig) -> None:
    """Fail with one clear line when a mandatory value (``???``) is not set, e.g. a dataset root.

    Where the data config documents its layout (``data.expected_layout``) the message shows it.
    """
    missing = [m for m in missing_keys(cfg) if not m.startswith("hydra.")]
    if not missing:
        return
    key = missing[0]
    hint = ""
    if key.startswith("data.") and cfg.get("data") is not None and cfg.data.get("expected_layout"):
        hint = f" (expected layout: {cfg.data.expected_layout})"
    raise DataError(None, f"config value '{key}' is required but not set; pass it on the command line, "
                          f"e.g. {key}={example_value(key)}{hint}")


def to_dict(cfg: DictConfig | dict | None) -> dict:
    if cfg is None:
        return {}
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return dict(cfg)


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts to ``a/b/c`` keys with scalar values (for TensorBoard hparams)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "/"))
        elif isinstance(v, (list, tuple)):
            out[key] = str(list(v))
        elif v is None or isinstance(v, (int, float, str, bool)):
            out[key] = "null" if v is None else v
        else:
            out[key] = str(v)
    return out
