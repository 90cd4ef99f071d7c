"""Project-wide error types.

`DataError` is raised for anything wrong with input data (missing file, wrong format,
malformed field). Its message is one line that names the file and the problem, so that the
command-line entry points can print it without a traceback. It pickles with its fields and can be
rebuilt from one argument (the whole message), so it survives worker processes (multiprocessing;
torch's DataLoader re-raises a worker's error as ``DataError("Caught DataError in DataLoader worker
process 0. ...<traceback>")``, whose original one-line message :func:`src.utils.runtime.cli_errors`
prints).
"""
from __future__ import annotations

from pathlib import Path


class DataError(ValueError):
    """A dataset, recording or cache file is missing or malformed."""

    def __init__(self, path: str | Path | None, problem: str | None = None, expected: str | None = None):
        if problem is None:  # DataError("the whole message"): how torch's DataLoader rebuilds it
            path, problem = None, "" if path is None else str(path)
        self.path = None if path is None else str(path)
        self.problem = problem
        self.expected = expected
        msg = problem if path is None else f"{path}: {problem}"
        if expected:
            msg += f" (expected: {expected})"
        super().__init__(msg)

    def __reduce__(self):
        # the constructor's own arguments (the default would call DataError(message), losing the fields)
        return (type(self), (self.path, self.problem, self.expected))
