"""A few bad inputs through the real processes (exit code, stderr), recorded warnings, file modes."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from src.utils.io import atomic_write_json
from tests.conftest import REPO
from tests.reliability._cli import assert_one_line_error, run_cli


def _run(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_train_bad_value_exit_2_one_line_and_no_empty_run_folder(tmp_path, tiny_city):
    p = _run("src.train", "trainer.max_epochs=abc", "data.preset=tiny", f"data.root={tiny_city}", cwd=tmp_path)
    assert_one_line_error(p.returncode, p.stderr, "trainer.max_epochs")
    assert not list(tmp_path.glob("logs/*/runs/*")), "a failed run left its run folder behind"


def test_evaluate_unwritable_output_fails_before_the_evaluation(tmp_path, ckpts):
    (tmp_path / "afile").write_text("x")
    p = _run("src.evaluate", f"ckpt_path={ckpts['finetune']}", f"output={tmp_path}/afile/r.json", cwd=tmp_path)
    line = assert_one_line_error(p.returncode, p.stderr, "afile")
    assert "is a file" in line
    assert "[stage] evaluate" not in p.stdout  # nothing was evaluated first


def test_complexity_unknown_model(tmp_path):
    p = _run("src.complexity", "only=[foo]", cwd=tmp_path)
    assert_one_line_error(p.returncode, p.stderr, "foo")


def test_clipped_pca_is_printed_and_recorded(tmp_path, tiny_city, ckpts, capsys):
    out = tmp_path / "r.json"
    code, err = run_cli("src.evaluate", [f"ckpt_path={ckpts['finetune']}", "data.preset=tiny", f"data.root={tiny_city}",
                                         "image_size=[48,64]", "log_tensorboard=false", "pca_dim=4096",
                                         f"output={out}"], tmp_path, capsys)
    assert code == 0, err[-3000:]
    assert "[warn] pca_dim=4096 clipped to" in err
    res = json.loads(out.read_text())
    assert any("pca_dim=4096 clipped" in w for w in res["warnings"])
    assert res["skipped_images"] == {"count": 0, "files": []}
    assert oct(out.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_outputs_get_the_umask_mode_not_0600(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
