"""Project-wide error types.

`DataError` is raised for anything wrong with input data (missing file, wrong format,
malformed field). Its message is one line that names the file and the problem, so that the
command-line entry points can print it without a traceback.
"""
from __future__ import annotations

from pathlib import Path


class DataError(ValueError):
    """A dataset, recording or cache file is missing or malformed."""

    def __init__(self, path: str | Path | None, problem: str, expected: str | None = None):
        self.path = None if path is None else str(path)
        self.problem = problem
        self.expected = expected
        msg = problem if path is None else f"{path}: {problem}"
        if expected:
            msg += f" (expected: {expected})"
        super().__init__(msg)
