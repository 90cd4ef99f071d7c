"""Review 7, multirun bookkeeping: a failed job leaves the combined table of the finished ones (rewritten
after every job), a bad-input job (cli_errors) fails alone while the sweep goes on, and a job with many
overrides gets a folder name within the file-name limit (conf/hydra/default.yaml, ${short_dirname:...}).

The sweeps run a small Hydra app of the test's own (seconds, not a training run) through the project's
cli_errors, its CombineResults callback and its conf/hydra/default.yaml."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

from tests.conftest import CONF, REPO

APP = """
import json, sys
from pathlib import Path
sys.path.insert(0, {repo!r})
import hydra
from hydra.core.hydra_config import HydraConfig
from src.utils.errors import DataError
from src.utils.runtime import cli_errors

@hydra.main(version_base="1.3", config_path=".", config_name="app")
@cli_errors
def main(cfg):
    if cfg.x == 0:
        raise DataError(None, "x=0: expected an integer >= 1")
    if cfg.x < 0:
        raise RuntimeError("the job crashed")
    out = Path(HydraConfig.get().runtime.output_dir)
    (out / "metrics.json").write_text(json.dumps({{"backbone": f"b{{cfg.x}}", "data": "d",
                                                  "metrics": {{"test/R@1": float(cfg.x)}}}}))

main()
"""

CONFIG = """
defaults:
  - _self_
  - hydra: default
x: 1
hydra:
  callbacks:
    combine_results:
      _target_: src.utils.hydra_callbacks.CombineResults
"""


def _sweep(tmp_path, *overrides: str, subdir: str | None = "${hydra.job.num}_x${x}"):
    app = tmp_path / "app"
    (app / "hydra").mkdir(parents=True)
    (app / "app.py").write_text(APP.format(repo=str(REPO)))
    (app / "app.yaml").write_text(CONFIG)
    shutil.copy(CONF / "hydra" / "default.yaml", app / "hydra" / "default.yaml")  # the project's job folders
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(app / "app.py"), "-m", *overrides, f"hydra.sweep.dir={sweep}",
           *([f"hydra.sweep.subdir={subdir}"] if subdir else [])]
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120), sweep


def test_a_bad_input_job_fails_alone_and_the_sweep_goes_on(tmp_path):
    """``src.train -m task.datamodule.batch_size=4,0,2``: the bad job's sys.exit(2) ended the sweep, so the
    third job never ran, and no combined.md was written."""
    p, sweep = _sweep(tmp_path, "x=4,0,2")
    assert p.returncode != 0, p.stderr                      # the sweep still fails
    assert (sweep / "2_x2" / "metrics.json").is_file(), p.stderr   # the job after the bad one ran
    assert not (sweep / "1_x0").exists()                    # a failed run leaves no folder behind
    rows = json.loads((sweep / "combined.json").read_text())
    assert [r["job"] for r in rows] == ["0_x4", "2_x2"]
    assert (sweep / "combined.md").read_text().splitlines()[2:] == ["| 0_x4 | b4 | d | 4.0 |", "| 2_x2 | b2 | d | 2.0 |"]
    assert "error: x=0: expected an integer >= 1" in p.stderr
    assert "[warn] multirun job 1_x0 failed; left out of combined.md" in p.stderr
    assert "1 job(s) failed (1_x0)" in p.stderr
    assert "Combined results of 2 jobs" in p.stdout         # the table is printed at the end all the same
    assert "Traceback" not in p.stderr


def test_a_crashed_job_leaves_the_table_of_the_finished_ones(tmp_path):
    """A failed job makes Hydra skip on_multirun_end, where combined.md was written: none was."""
    p, sweep = _sweep(tmp_path, "x=3,-1")
    assert p.returncode != 0 and "the job crashed" in p.stderr
    assert [r["job"] for r in json.loads((sweep / "combined.json").read_text())] == ["0_x3"]
    assert "| 0_x3 | b3 | d | 3.0 |" in (sweep / "combined.md").read_text()
    assert "[warn] multirun job 1_x-1 failed" in p.stderr


def test_a_sweep_without_failures_is_combined_as_before(tmp_path):
    p, sweep = _sweep(tmp_path, "x=1,2")
    assert p.returncode == 0, p.stderr
    assert [r["job"] for r in json.loads((sweep / "combined.json").read_text())] == ["0_x1", "1_x2"]
    assert p.stdout.count("Combined results of 2 jobs") == 1 and "failed" not in p.stderr


def test_many_overrides_give_a_job_folder_within_the_file_name_limit(tmp_path):
    """``src.train -m`` with a dozen overrides: OSError File name too long (the folder was
    <num>_<every override>)."""
    extra = [f"+option_number_{i:02d}.some_long_setting_name=value_{i:02d}_abcdefghij" for i in range(12)]
    p, sweep = _sweep(tmp_path, "x=1,2", *extra, subdir=None)   # the project's default job folder name
    assert p.returncode == 0, p.stderr[-3000:]
    jobs = sorted(d.name for d in sweep.iterdir() if d.is_dir())
    assert len(jobs) == 2 and all(len(j.encode()) <= 2 + 120 for j in jobs), jobs
    assert jobs[0].startswith("0_+option_number_00.some_long_setting_name=value_00_abcdefghij,")
    assert jobs[0].split("~")[-1] != jobs[1].split("~")[-1]     # the hash of the whole name tells them apart
    assert [r["job"] for r in json.loads((sweep / "combined.json").read_text())] == jobs


def test_short_job_folder_names_are_kept_exactly():
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf, open_dict

    from src.utils.resolvers import short_dirname

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["backbone=alexnet", "trainer.max_epochs=3",
                                                      "task.image_size=[48,64]"], return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.job.num = 3
    subdir = OmegaConf.select(cfg, "hydra.sweep.subdir")
    assert subdir == "3_backbone=alexnet,task.image_size=[48,64],trainer.max_epochs=3"
    assert short_dirname("a" * 120) == "a" * 120 and short_dirname("") == ""
    long = short_dirname("a=" + "é" * 200)                  # cut on a character, within 120 bytes
    assert len(long.encode()) <= 120 and long.startswith("a=éé") and len(long.split("~")[1]) == 8
