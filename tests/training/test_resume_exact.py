"""Exact resume: SIGKILL mid-epoch, resume, SIGKILL again, resume == one uninterrupted seeded run.

Tiny city: 20 training queries, 4 per step -> 5 steps per epoch; the mining cache is
refreshed every 8 queries (also inside epochs), ``last.ckpt`` every 2 steps and at epoch ends,
2 epochs. The first run is killed at the start of step 3 (epoch 0; last.ckpt from step 2), the
resumed one at the start of step 7 (epoch 1; last.ckpt from step 6), the third runs to the end.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.conftest import REPO

ARGS = ["data.preset=tiny", "task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000",
        "task.netvlad_init.num_images=40", "task.netvlad_init.cache=false", "task.module.bn_images=16",
        "task.module.refresh_every=8", "task.datamodule.eval_batch_size=64", "trainer.max_epochs=2",
        "callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "callbacks.early_stopping=null",
        "callbacks.last_checkpoint.every_n_train_steps=2", "logger=csv", "task.module.log_images=false",
        "trainer.log_every_n_steps=1", "+logger.csv.flush_logs_every_n_steps=1"]


def _train(root: Path, city: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "src.train", *ARGS, f"paths.root_dir={root}", f"data.root={city}", *extra]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1200)


def _killed_at(step: int) -> list[str]:
    return [f"+callbacks.kill._target_=tests.training._kill.SigkillAt", f"+callbacks.kill.step={step}"]


def _last(root: Path) -> Path:
    return max(root.glob("logs/train/runs/*/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime)


@pytest.mark.slow  # four training processes: 7 min 52 s on the shared 2-core machine (> 60 s)
def test_sigkill_resume_sigkill_resume_equals_uninterrupted(tmp_path, tiny_city):
    ref = _train(tmp_path / "ref", tiny_city)
    assert ref.returncode == 0, ref.stderr[-3000:]

    runs = tmp_path / "killed"
    first = _train(runs, tiny_city, *_killed_at(3))
    assert first.returncode == -signal.SIGKILL, first.stderr[-3000:]
    ckpt = _last(runs)
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert (state["global_step"], state["epoch"]) == (2, 0) and "mining_refresh" in state  # mid-epoch state

    second = _train(runs, tiny_city, f"ckpt_path={ckpt}", *_killed_at(7))
    assert second.returncode == -signal.SIGKILL, second.stderr[-3000:]
    ckpt = _last(runs)
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert (state["global_step"], state["epoch"]) == (6, 1)

    third = _train(runs, tiny_city, f"ckpt_path={ckpt}")
    assert third.returncode == 0, third.stderr[-3000:]

    assert _last(runs).parent == ckpt.parent  # the resumed runs keep writing into the first run's folder
    a = torch.load(_last(tmp_path / "ref"), map_location="cpu", weights_only=True)
    b = torch.load(_last(runs), map_location="cpu", weights_only=True)
    assert a["global_step"] == b["global_step"] == 10
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    ma = json.loads(next((tmp_path / "ref").glob("logs/train/runs/*/metrics.json")).read_text())["metrics"]
    mb = json.loads(max(runs.glob("logs/train/runs/*/metrics.json"), key=lambda p: p.stat().st_mtime)
                    .read_text())["metrics"]
    keys = [k for k in ma if k.startswith(("val/", "test/"))]
    assert any(k.startswith("test/R@") for k in keys) and any(k.startswith("val/R@") for k in keys)
    assert {k: mb.get(k) for k in keys} == {k: ma[k] for k in keys}
    # every training step's loss, across the three interrupted processes (a re-run step counts once,
    # from its last run); Lightning's epoch means are not checkpointed, so train/loss_epoch of an
    # epoch that was resumed covers only its steps after the resume and is not compared
    assert _step_losses(tmp_path / "ref") == _step_losses(runs)
    assert len(_step_losses(runs)) == 10


def _step_losses(root: Path) -> dict[int, float]:
    out: dict[int, float] = {}
    for f in sorted(root.glob("logs/train/runs/*/csv/metrics.csv"), key=lambda p: p.stat().st_mtime):
        rows = f.read_text().splitlines()
        head = rows[0].split(",")
        for r in rows[1:]:
            v = dict(zip(head, r.split(",")))
            if v.get("train/loss_step"):
                out[int(v["step"])] = float(v["train/loss_step"])
    return out


def test_refresh_counter_survives_an_epoch_end_checkpoint():
    """The BatchNorm recalibration seed is (epoch, refresh count): the count is saved in every checkpoint,
    not only in mid-epoch ones, so an epoch-end resume draws the same recalibration images."""
    from src.training.finetune_module import FinetuneModule

    m = FinetuneModule.__new__(FinetuneModule)      # the hooks only: no network needed
    m._n_refresh, m._trainer = 3, None
    ckpt: dict = {}
    m.on_save_checkpoint(ckpt)
    assert ckpt["n_refresh"] == 3 and "mining_refresh" not in ckpt
    r = FinetuneModule.__new__(FinetuneModule)
    r._n_refresh = 0
    r.on_load_checkpoint(ckpt)
    assert r._n_refresh == 3


@pytest.mark.slow  # three short training runs on the tiny city (~75 s)
def test_resume_from_an_epoch_end_last_ckpt_equals_uninterrupted(tmp_path, tiny_city):
    from omegaconf import open_dict

    from src.train import train
    from tests.conftest import compose_cfg

    common = ["data.preset=tiny", "callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "logger=csv",
              "callbacks.early_stopping=null", "test=false", "task.module.log_images=false", "task.image_size=[48,64]",
              "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40",
              "task.netvlad_init.cache=false", "task.datamodule.eval_batch_size=64", "task.module.bn_images=16",
              "trainer.limit_train_batches=2"]

    def run(name, extra):
        cfg = compose_cfg("train", common + extra, tmp_path / name)
        with open_dict(cfg):
            cfg.paths.data_dir = str(tiny_city.parent.parent)
            cfg.data.root = str(tiny_city)
        return train(cfg)

    ref = run("ref", ["trainer.max_epochs=2"])
    one = run("one", ["trainer.max_epochs=1"])
    last = Path(one["output_dir"]) / "checkpoints" / "last.ckpt"
    assert "mining_refresh" not in torch.load(last, map_location="cpu", weights_only=True)  # an epoch-end save
    run("resumed", ["trainer.max_epochs=2", f"ckpt_path={last}"])   # a resumed run goes on in its run folder
    a = torch.load(Path(ref["output_dir"]) / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    b = torch.load(last, map_location="cpu", weights_only=True)
    assert a["global_step"] == b["global_step"] == 4
    for k, v in a["state_dict"].items():
        assert torch.equal(v, b["state_dict"][k]), k
