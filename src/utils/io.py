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
import secrets
import shutil
import signal
import stat
import string
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from src.utils.errors import DataError


#: Temporary files of :func:`atomic_path` are ``.tmp-XXXXXXXX<suffix>`` (8 random characters from
#: :func:`tempfile.mkstemp`): short, so that a target name near the file-system limit (255 bytes)
#: still works, and hidden. :func:`src.utils.cache.prune` recognises them by :func:`temp_glob`.
TMP_PREFIX = ".tmp-"
_MAX_SUFFIX = 64  # a longer "suffix" is no format extension (``a.<200 chars>``): the temp goes without it


class OutputWriteError(DataError, OSError):
    """An output file could not be written (no space left, the file-size limit, no permission): a one-line
    DataError naming the output, ``<path>: cannot write (<reason>)``. Also an OSError (with the
    original ``errno`` / ``strerror``), so that a caller that catches OSError around a write still does."""

    def __init__(self, path: str | Path | None, problem: str | None = None, expected: str | None = None, *,
                 errno: int | None = None, strerror: str | None = None):
        super().__init__(path, problem, expected)
        self.errno, self.strerror = errno, strerror

    __str__ = BaseException.__str__  # the one-line message, not OSError's "[Errno N] ..."

    @classmethod
    def of(cls, path: str | Path, exc: OSError) -> "OutputWriteError":
        reason = exc.strerror or str(exc) or type(exc).__name__
        return cls(path, f"cannot write ({reason})", errno=exc.errno, strerror=exc.strerror)


def _about_other_file(exc: OSError, tmp: Path) -> bool:
    """``exc`` names a file that is neither ``tmp`` nor one of its variants (``tmp<ext>``): an error reading
    some input inside the writer, to pass on unchanged rather than report as this output's."""
    names = [os.fsdecode(os.fspath(n)) for n in (exc.filename, exc.filename2)
             if isinstance(n, (str, bytes, os.PathLike))]
    if not names:
        return False  # write(2) / close(2) errors (EFBIG, ENOSPC) name no file: this output's
    return not any(n.startswith(str(tmp)) for n in names)


class UnusablePathError(DataError):
    """A path whose lookup (``stat``) failed with something other than "does not exist": a part over the file
    system's name limit (ENAMETOOLONG), a symlink loop (ELOOP), a folder on the way that may not be searched
    (EACCES). One line, ``<path>: [<key>: ]cannot use this path (<strerror>)``; ``errno`` / ``strerror`` kept."""

    def __init__(self, path: str | Path | None, problem: str | None = None, expected: str | None = None, *,
                 errno: int | None = None, strerror: str | None = None):
        super().__init__(path, problem, expected)
        self.errno, self.strerror = errno, strerror

    @classmethod
    def of(cls, path: str | Path, exc: OSError, key: str | None = None) -> "UnusablePathError":
        reason = exc.strerror or str(exc) or type(exc).__name__
        return cls(path, f"{key + ': ' if key else ''}cannot use this path ({reason})", errno=exc.errno,
                   strerror=reason)


def stat_path(path: str | Path, follow: bool = True, key: str | None = None) -> os.stat_result | None:
    """``os.stat`` (``follow=False``: ``os.lstat``) of ``path``; None when it does not exist (or a part of it
    is a file). Any other OSError -- a name over 255 bytes, a symlink loop, no search permission -- is the
    one-line DataError of :meth:`UnusablePathError.of` naming ``path`` (and the option ``key``), not a traceback."""
    try:
        return (os.stat if follow else os.lstat)(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise UnusablePathError.of(path, exc, key) from None


def is_folder(path: str | Path, key: str | None = None) -> bool:
    """``path`` is a folder (or a link to one); False when it does not exist or is not a folder. Unlike
    ``Path.is_dir`` a path that cannot be looked up (a name over 255 bytes, a symlink loop) is a one-line
    DataError naming it (:func:`stat_path`), not a traceback or a silent False."""
    st = stat_path(path, key=key)
    return st is not None and stat.S_ISDIR(st.st_mode)


def special_file_kind(path: str | Path, follow: bool = True, key: str | None = None) -> str | None:
    """What ``path`` is when it exists and is not a regular file: ``"a folder"``, ``"a character device"``,
    ``"a block device"``, ``"a FIFO"``, ``"a socket"`` (``"a special file"`` otherwise); None for a regular
    file or a path that does not exist. ``follow``: look through a symlink at its target. A path that cannot
    be looked up (ENAMETOOLONG, ELOOP, EACCES) is a one-line DataError naming it (:func:`stat_path`)."""
    st = stat_path(path, follow, key)
    if st is None:
        return None
    mode = st.st_mode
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
    kind = special_file_kind(path, key=key)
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
    A write that fails (an OSError from the writer, the chmod or the rename: the file-size limit, no
    space, no permission) raises :class:`OutputWriteError` naming ``path``; the temporary is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    try:
        if path.is_symlink():
            path = Path(os.path.realpath(path))  # write through to the link's target, keep the link
        check_regular_target(path)
    except OSError as exc:  # a name over 255 bytes (is_symlink's lstat)
        raise OutputWriteError.of(path, exc) from exc
    except UnusablePathError as exc:  # the target's stat: a symlink loop, no search permission
        raise OutputWriteError(path, f"cannot write ({exc.strerror})", errno=exc.errno,
                               strerror=exc.strerror) from exc
    sfx = suffix if suffix is not None else path.suffix
    if len(os.fsencode(sfx)) > _MAX_SUFFIX:
        sfx = ""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=sfx, dir=path.parent)
        os.close(fd)
    except OSError as exc:  # a read-only folder, no space (inodes) left
        raise OutputWriteError.of(path, exc) from exc
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
        except OSError as exc:  # the writer's: EFBIG (ulimit -f), ENOSPC, EACCES, EIO
            if _about_other_file(exc, tmp_path):
                raise
            raise OutputWriteError.of(path, exc) from exc
        _check_not_redirected(tmp_path, path)
        check_regular_target(path)  # again: a node may have been created there meanwhile
        try:
            try:
                mode = stat.S_IMODE(os.stat(path).st_mode)  # keep an existing file's mode (0600 stays 0600)
            except FileNotFoundError:
                mode = 0o666 & ~_umask()  # mkstemp creates 0600; a new output gets any new file's mode
            with contextlib.suppress(FileNotFoundError):
                os.chmod(tmp_path, mode)
            os.replace(tmp_path, path)
        except OSError as exc:
            raise OutputWriteError.of(path, exc) from exc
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


_NAME_CHARS = string.ascii_lowercase + string.digits + "_"


def _fresh_temp_name(parent: Path, suffix: str) -> Path:
    """A name in ``parent`` matched by :func:`temp_glob` that nothing holds yet (nothing is created)."""
    if len(os.fsencode(suffix)) > _MAX_SUFFIX:
        suffix = ""
    while True:
        p = parent / f"{TMP_PREFIX}{''.join(secrets.choice(_NAME_CHARS) for _ in range(8))}{suffix}"
        if not os.path.lexists(p):
            return p


def _remove_path(p: Path) -> None:
    """Remove a file, a link (not its target) or a folder tree; nothing when it does not exist."""
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _remove_temp(tmp: Path) -> None:
    """A staged temporary and the variants a writer appending its own extension made (``tmp<ext>``)."""
    _remove_path(tmp)
    for stray in tmp.parent.glob(glob.escape(tmp.name) + ".*"):
        _remove_path(stray)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT / SIGTERM back for the few renames of :func:`output_set`'s commit (main thread only;
    elsewhere nothing changes): a Ctrl-C then lands after the set is complete, not between two files."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError, OSError):
            old[sig] = signal.signal(sig, lambda s, _f: got.append(s))
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(got):
            signal.raise_signal(sig)  # now handled as it would have been (KeyboardInterrupt, termination)


def _translate(exc: BaseException, staged: dict[Path, Path]) -> BaseException | None:
    """An error about a staged temporary (or a file inside a staged folder), re-said about the final path."""
    if isinstance(exc, OutputWriteError) and exc.path is not None:
        name = exc.path
    elif isinstance(exc, OSError) and isinstance(exc.filename, (str, bytes, os.PathLike)):
        name = os.fsdecode(os.fspath(exc.filename))
    else:
        return None
    for final, tmp in staged.items():
        t = str(tmp)
        if name == t or name.startswith(t + os.sep):
            shown = str(final) + name[len(t):]
            if isinstance(exc, OutputWriteError):
                return OutputWriteError(shown, exc.problem, exc.expected, errno=exc.errno, strerror=exc.strerror)
            return OutputWriteError.of(shown, exc)
    return None


@contextlib.contextmanager
def output_set(stale: Iterable[str | Path] = ()) -> Iterator[Callable[[str | Path], Path]]:
    """Replace a run's output files as one set. Inside the block, ``stage(final_path)`` returns a temporary
    path beside final_path (same folder, a name matched by :func:`temp_glob`) for the caller to write to
    with the atomic writers or any writer. On normal exit every staged file is renamed onto its final
    path, then the ``stale`` paths that are not among the finals are removed (files and links; a folder of
    such a name is left alone: it is the user's, not an output of this run). On an
    exception the staged temporaries are removed and nothing in place changes, and the exception
    propagates.

    Nothing is created at the staged path: the caller writes a file there (``atomic_write_json(tmp,
    ...)``, ``fig.savefig(tmp)``; the name keeps the final's suffix, for writers that infer the format)
    or creates a folder there and fills it (an output folder such as ``grids/``: the old folder is moved
    aside and removed only once the new one is in place). A final that is a symlink is written through
    (its target is replaced); an existing file's permission bits are kept. An error about a staged
    temporary (:class:`OutputWriteError`, an OSError naming it) is re-raised naming the final path. A
    staged path the block left unwritten is an error (RuntimeError) and nothing is replaced. SIGINT /
    SIGTERM during the renames are held back until they are done."""
    staged: dict[Path, Path] = {}  # final -> temporary, in staging order

    def key(final: str | Path) -> Path:
        """The path a final is kept under: a link's target (written through), absolute."""
        final = Path(final)
        return Path(os.path.abspath(os.path.realpath(final) if final.is_symlink() else final))

    def stage(final: str | Path) -> Path:
        try:
            final = key(final)
        except OSError as exc:  # is_symlink's lstat: a name over 255 bytes
            raise OutputWriteError.of(final, exc) from exc
        if final in staged:
            return staged[final]
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputWriteError.of(final, exc) from exc
        tmp = _fresh_temp_name(final.parent, final.suffix)
        staged[final] = tmp
        return tmp

    def discard(final: str | Path) -> None:
        """Drop a staged output the block gave up on (an optional output whose writer failed and was
        caught): its temporary is removed and the final path is left as it was."""
        tmp = staged.pop(key(final), None)
        if tmp is not None:
            _remove_temp(tmp)

    stage.discard = discard  # type: ignore[attr-defined]
    try:
        yield stage
        _commit(staged, stale)
    except BaseException as exc:
        for tmp in staged.values():
            _remove_temp(tmp)
        said = _translate(exc, staged)
        if said is not None:
            raise said from exc
        raise


def _commit(staged: dict[Path, Path], stale: Iterable[str | Path]) -> None:
    """:func:`output_set`'s normal exit: check every staged output, rename them all, remove the stale."""
    for final, tmp in staged.items():
        if not os.path.lexists(tmp):
            strays = sorted(tmp.parent.glob(glob.escape(tmp.name) + ".*"))
            how = (f" (the writer wrote '<temporary>{strays[0].name[len(tmp.name):]}': it appends its own "
                   f"extension)") if strays else ""
            raise RuntimeError(f"{final}: staged output was not written{how}")
        if not tmp.is_dir():
            _check_not_redirected(tmp, final)
            check_regular_target(final)  # a file onto a folder / device / FIFO: refused, nothing replaced
    new_mode = 0o666 & ~_umask()
    aside: list[Path] = []
    with _signals_deferred():
        for final, tmp in staged.items():
            old = None
            try:
                if tmp.is_dir():
                    if os.path.lexists(final):
                        old = _fresh_temp_name(final.parent, final.suffix)
                        os.rename(final, old)  # moved aside, removed once the whole set is in place
                else:
                    try:
                        mode = stat.S_IMODE(os.stat(final).st_mode)
                    except FileNotFoundError:
                        mode = new_mode
                    os.chmod(tmp, mode)
                os.replace(tmp, final)
            except OSError as exc:
                if old is not None and not os.path.lexists(final):
                    with contextlib.suppress(OSError):
                        os.rename(old, final)  # the old folder back in place
                raise OutputWriteError.of(final, exc) from exc
            if old is not None:
                aside.append(old)
        finals = set(staged)
        for p in stale:
            p = Path(os.path.abspath(p))
            if p in finals or (p.is_symlink() and Path(os.path.realpath(p)) in finals):
                continue
            if p.is_dir() and not p.is_symlink():
                continue  # a folder of an output's name is the user's: never removed as a stale output
            _remove_path(p)
        for old in aside:
            _remove_path(old)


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
