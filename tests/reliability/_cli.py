"""Run an entry point's ``main()`` in-process as the command line would (``sys.argv`` patched).

Cheaper than a subprocess per case (no 7 s torch/Lightning import); a few cases in
``test_cli_end_to_end.py`` run the real processes to prove the exit code and stderr there too.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path

@contextmanager
def _cwd(path: Path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def _point_log_handlers_at(stream) -> None:
    """Console log handlers made by earlier in-process runs hold pytest's previous capture stream."""
    import logging

    loggers = [logging.getLogger()] + [logging.getLogger(n) for n in list(logging.root.manager.loggerDict)]
    for lg in loggers:
        for h in getattr(lg, "handlers", []):
            if type(h) is logging.StreamHandler:
                h.stream = stream  # setStream() would flush the closed one


def run_cli(module: str, args: list[str], cwd: Path, capsys) -> tuple[int, str]:
    """``(exit code, stderr)`` of ``python -m module *args``, run in-process (``runpy``) from ``cwd``."""
    import runpy
    import warnings

    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    old_argv = sys.argv
    sys.argv = [module, *args]
    capsys.readouterr()
    _point_log_handlers_at(sys.stderr)
    code = 0
    try:
        with _cwd(cwd), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*found in sys.modules.*", category=RuntimeWarning)
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = old_argv
        GlobalHydra.instance().clear()
    return code, capsys.readouterr().err


def assert_one_line_error(code: int, err: str, expect: str) -> str:
    """Exit code 2, no traceback, exactly one ``error:`` line, naming ``expect`` (file or key)."""
    assert "Traceback" not in err, err[-3000:]
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 2, f"exit {code}\n{err[-3000:]}"
    assert len(lines) == 1, err[-3000:]
    assert expect in lines[0], f"{expect!r} not in {lines[0]!r}"
    return lines[0]
