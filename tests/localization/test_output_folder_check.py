"""Output folders that cannot be created are refused before any work (README, Bad input): one line, exit 2."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from src.utils.errors import DataError
from src.utils.validate import check_writable_dir

ROOT = Path(__file__).resolve().parents[2]


def test_check_writable_dir(tmp_path):
    (tmp_path / "afile").write_text("x")
    assert check_writable_dir(tmp_path / "new" / "deeper", "output") == tmp_path / "new" / "deeper"
    assert check_writable_dir(tmp_path, "output") == tmp_path
    with pytest.raises(DataError, match="output is a file, expected a folder"):
        check_writable_dir(tmp_path / "afile", "output")
    with pytest.raises(DataError, match="is a file, not a folder"):
        check_writable_dir(tmp_path / "afile" / "out", "output")


@pytest.mark.parametrize("args", [
    ["-m", "src.localize", "vpr=oracle", "walk=short", "walks=1"],
    ["-m", "src.retrieve", "database=nowhere_db", "queries=nowhere_q", "ckpt_path=nowhere.ckpt"],
], ids=["localize-walk", "retrieve"])
def test_unwritable_output_is_one_line_before_the_run(tmp_path, args):
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "out"
    r = subprocess.run([sys.executable, *args, f"output={out}", f"paths.root_dir={tmp_path}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(err) == 1 and "output" in err[0] and "is a file, not a folder" in err[0], err
    assert "Traceback" not in r.stderr
    assert not any((tmp_path / "logs").rglob("*.json")) if (tmp_path / "logs").exists() else True
