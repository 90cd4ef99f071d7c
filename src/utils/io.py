"""Atomic file writes: write to a temporary file in the same folder, then rename.

A crash or a bad input never leaves a half-written or corrupted output behind: the old file
(if any) stays intact until the new one is complete.
"""
from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence


#: Temporary files of :func:`atomic_path` are ``.tmp-XXXXXXXX<suffix>`` (8 random characters from
#: :func:`tempfile.mkstemp`): short, so that a target name near the file-system limit (255 bytes)
#: still works, and hidden. :func:`src.utils.cache.prune` recognises them by :func:`temp_glob`.
TMP_PREFIX = ".tmp-"
_MAX_SUFFIX = 64  # a longer "suffix" is no format extension (``a.<200 chars>``): the temp goes without it


def special_file_kind(path: str | Path, follow: bool = True) -> str | None:
    """What ``path`` is when it exists and is not a regular file: ``"a folder"``, ``"a character device"``,
    ``"a block device"``, ``"a FIFO"``, ``"a socket"`` (``"a special file"`` otherwise); None for a regular
    file or a path that does not exist. ``follow``: look through a symlink at its target."""
    try:
        mode = (os.stat if follow else os.lstat)(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None
    if stat.S_ISREG(mode):
        return None
    for test, word in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return word
    return "a special file"


def check_regular_target(path: str | Path, key: str | None = None) -> None:
    """An output ``path`` that exists must be a regular file: renaming a new file onto a device or FIFO
    (``/dev/null``, a named pipe) would replace that node with a regular file. A one-line DataError naming
    ``path`` (and the option ``key``) otherwise."""
    from src.utils.errors import DataError

    kind = special_file_kind(path)
    if kind is None:
        return
    where = f"{key}: " if key else ""
    if kind == "a folder":
        raise DataError(path, f"{where}is a folder, expected a file path")
    raise DataError(path, f"{where}not a regular file ({kind}): give a file path")


def temp_glob(suffix: str = "*") -> str:
    """Glob of :func:`atomic_path`'s temporary files for targets ending in ``suffix`` (e.g. ``.npy``)."""
    return TMP_PREFIX + "?" * 8 + suffix


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``.

    ``suffix`` defaults to the target's suffix so that writers that infer the format from the
    extension (``savemat``, ``cv2.imwrite``, ``np.save``) behave as for the real name. A symlink
    is written through (its target is replaced, the link stays); the output keeps an existing
    file's permission bits, a new file gets 0666 minus the umask. A writer that wrote to
    ``tmp + its own extension`` instead of ``tmp`` (``np.save`` to a name without ``.npy``) is an
    error, not an empty output. An existing ``path`` (or link target) that is not a regular file -- a
    folder, a device such as ``/dev/null``, a FIFO -- is refused with a DataError before anything is
    written (:func:`check_regular_target`): the rename would replace the node with a regular file.
    """
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))  # write through to the link's target, keep the link
    check_regular_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sfx = suffix if suffix is not None else path.suffix
    if len(os.fsencode(sfx)) > _MAX_SUFFIX:
        sfx = ""
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=sfx, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        _check_not_redirected(tmp_path, path)
        check_regular_target(path)  # again: a node may have been created there meanwhile
        try:
            mode = stat.S_IMODE(os.stat(path).st_mode)  # keep an existing file's mode (0600 stays 0600)
        except FileNotFoundError:
            mode = 0o666 & ~_umask()  # mkstemp creates 0600; a new output gets any new file's mode
        with contextlib.suppress(FileNotFoundError):
            os.chmod(tmp_path, mode)
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _check_not_redirected(tmp: Path, path: Path) -> None:
    """The writer left ``tmp`` empty and wrote ``tmp<ext>`` (it appends its own extension): an error."""
    try:
        if tmp.stat().st_size:
            return
    except FileNotFoundError:
        return
    strays = sorted(tmp.parent.glob(glob.escape(tmp.name) + ".*"))
    if not strays:
        return
    for p in strays:
        with contextlib.suppress(OSError):
            p.unlink()
    ext = strays[0].name[len(tmp.name):]
    raise ValueError(f"{path}: the writer wrote to '<temporary file>{ext}' instead of the path it was given "
                     f"(it appends its own extension); name the output with that extension ({path.name}{ext}) "
                     f"or pass atomic_path(..., suffix='{ext}')")


def _umask() -> int:
    """The process umask, read without changing it where the OS tells it (Linux ``/proc``), so that
    threads creating files meanwhile are not affected; elsewhere set and restore."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)  # the only portable way to read it: set and restore
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_json(path: str | Path, obj: Any, indent: int = 2, *, allow_nan: bool = False) -> None:
    """``obj`` as strict JSON: a non-finite float (NaN, +-inf; numpy scalars and arrays included, at any
    depth) is written as ``null``, as JSON has no such numbers (``json.dumps`` would write the tokens
    ``NaN`` / ``Infinity``, which strict readers refuse). numpy scalars / arrays become numbers / lists,
    paths strings. ``allow_nan=True``: those tokens instead, for a file only this project reads back
    and that must round-trip NaN."""
    if not allow_nan:
        obj = _strict(obj)
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=False, allow_nan=allow_nan,
                                       default=_strict_default if not allow_nan else _json_default) + "\n")


def atomic_write_with(path: str | Path, writer: Callable[[Path], None]) -> None:
    """Call ``writer(tmp_path)`` and rename the result onto ``path``."""
    with atomic_path(path) as tmp:
        writer(tmp)


def _strict(o: Any) -> Any:
    """``o`` with every non-finite float (also in numpy scalars and arrays) replaced by None."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_strict(v) for v in o]
    if type(o).__module__ == "numpy":  # np.generic / np.ndarray: without importing numpy for plain data
        return _strict(_json_default(o))
    return o


def _strict_default(o: Any) -> Any:
    return _strict(_json_default(o))


def _json_default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def remove_files(folder: str | Path, pattern: str) -> None:
    """Remove the files of ``folder`` matching ``pattern`` (a previous run's figures / event files in a
    reused output folder), then the folder itself when that leaves it empty; nothing else is touched."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for old in folder.glob(pattern):
        if old.is_file():
            with contextlib.suppress(FileNotFoundError):
                old.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()


def remove_previous_outputs(out: str | Path, names: Sequence[str] = (), tensorboard: str | None = None) -> None:
    """Remove a previous run's outputs from a reused folder before a new run writes there, so that old
    figures or event files never sit beside new tables: the files ``names`` (the tool's own file names)
    and, in the folder ``tensorboard``, TensorBoard's event files (``events.out.tfevents.*``; the folder
    itself when that leaves it empty). Nothing else is touched."""
    out = Path(out)
    for name in names:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()
    if tensorboard:
        remove_files(out / tensorboard, "events.out.tfevents.*")
