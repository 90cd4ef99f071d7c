"""benchmarks/paper_table.py on a tiny two-backbone `experiment=paper_synthetic` sweep.

The README's table command runs here exactly as written (tests/test_readme_commands.py exempts it),
over ``logs/paper_synthetic/multiruns`` (its latest sweep) of a tiny two-backbone sweep of the
README's multirun (the tiny city, a few steps; the five-backbone multirun itself runs in
tests/test_readme_commands.py). The table must carry the jobs' own test
figures, the same figures when the checkpoints are evaluated again, the budget, the machine and the
paper's ranking, and a figure.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, scratch_project

TINY = ["data.preset=tiny", "task.image_size=[48,64]", "pretrain_stage.task.image_size=[32,32]",
        "pretrain_stage.trainer.max_epochs=1", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
        "task.module.bn_images=16", "task.netvlad_init.num_images=40", "task.netvlad_init.num_descriptors=2000",
        "callbacks.rich_progress_bar=null", "hydra.sweep.subdir=${hydra.job.num}_${backbone.name}"]
PY = ".venv/bin/python"


def _run(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(cwd / PY), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, tiny_city) -> Path:
    w = scratch_project(tmp_path_factory.mktemp("paper"), tiny_city, "paper_tiny_seed0")  # the experiment's own city root
    p = _run(["-m", "src.train", "-m", "experiment=paper_synthetic", "backbone=msgc,alexnet", *TINY], w)
    assert p.returncode == 0, p.stderr[-4000:]
    sweeps = sorted((w / "logs" / "paper_synthetic" / "multiruns").iterdir())
    assert len(sweeps) == 1
    return sweeps[0]


def test_table_from_a_two_backbone_sweep(sweep):
    from benchmarks.paper_table import cpu_model

    w = sweep.parents[3]
    # the README's command, as written
    p = _run(["benchmarks/paper_table.py", "logs/paper_synthetic/multiruns", "--figure",
              "docs/figures/recall_vs_cost.png"], w)
    assert p.returncode == 0, p.stderr[-4000:]
    assert (w / "docs" / "figures" / "recall_vs_cost.png").read_bytes()[:4] == b"\x89PNG"
    assert f"latest sweep under logs/paper_synthetic/multiruns: {sweep.name}" in p.stdout
    rows = json.loads((sweep / "paper_table.json").read_text())
    assert sorted(r["backbone"] for r in rows) == ["alexnet", "msgc"]
    md = (sweep / "paper_table.md").read_text()
    assert cpu_model() in md and "1 thread(s)" in md
    assert "scene pretraining 1 epochs at 32x32" in md and "2 steps of 4 queries x (1 + 1 + 5) at 48x64" in md
    assert "MSGC-NetVLAD close to VGG16-NetVLAD" in md
    for r in rows:
        job = json.loads((sweep / r["job"] / "metrics.json").read_text())
        assert r["synthetic_test"]["recall"]["R@1"] == pytest.approx(job["metrics"]["test/R@1"])
        night = r["synthetic_test"]["by_condition"]["night"]["R@1"]
        assert night == pytest.approx(job["metrics"]["test/night/R@1"])
        assert r["global_step"] == 2 and r["params_M"] > 1.0 and r["images_per_s"] > 0
        assert len(r["train_loss_per_epoch"]) == 1  # one epoch logged, read back from TensorBoard
        assert f"| {r['global_step']} |" in md
    # ranked by R@1, each row names its place and the paper's
    r1 = [float(line.split("|")[2]) for line in md.splitlines() if line.startswith("| ") and "NetVLAD" in line]
    assert len(r1) == 2 and r1 == sorted(r1, reverse=True)
    chance = rows[0]["synthetic_test_chance"]
    assert 0 < chance["R@1"] < chance["R@5"] < chance["R@25"] < 100
    assert "| chance (random ranking) |" in md
    png = (sweep / "recall_vs_cost.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_reevaluated_checkpoints_give_the_jobs_figures(sweep, tmp_path):
    """--reevaluate reads the best checkpoints again (input_norm included): same recall as the job's test."""
    w = sweep.parents[3]
    fig = tmp_path / "fig" / "recall_vs_cost.png"
    p = _run(["benchmarks/paper_table.py", str(sweep), "--reevaluate", "--no-speed", "--figure", str(fig)], w)
    assert p.returncode == 0, p.stderr[-4000:]
    assert fig.is_file()
    for r in json.loads((sweep / "paper_table.json").read_text()):
        job = json.loads((sweep / r["job"] / "metrics.json").read_text())
        assert "source" not in r["synthetic_test"]  # evaluated, not read
        for n in (1, 5, 10):
            assert r["synthetic_test"]["recall"][f"R@{n}"] == pytest.approx(job["metrics"][f"test/R@{n}"], abs=1e-3)


def test_not_a_sweep_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "paper_table.py"), str(tmp_path)],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"error: {tmp_path}: no combined.json and no <job>/metrics.json here or in a sub-folder "
        "(expected: a src.train multirun directory (or the multiruns/ folder above it))"]
