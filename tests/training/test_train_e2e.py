"""End-to-end training on the tiny synthetic city: fast_dev_run, determinism, resume, DDP."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import open_dict

from src.train import train
from tests.conftest import REPO, compose_cfg

COMMON = ["data.preset=tiny", "callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "logger=csv"]
TINY = COMMON + ["task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000",
                 "task.netvlad_init.num_images=40", "task.datamodule.eval_batch_size=64"]


def _cfg(tmp_path: Path, tiny_city: Path, extra: list[str], base: list[str] = TINY):
    cfg = compose_cfg("train", base + extra, tmp_path)
    with open_dict(cfg):
        cfg.paths.data_dir = str(tiny_city.parent.parent)  # data root/synthetic/tiny_seed0
        cfg.data.root = str(tiny_city)
    return cfg


def test_fast_dev_run(tmp_path, tiny_city):
    cfg = _cfg(tmp_path, tiny_city, ["debug=fast_dev_run"])
    result = train(cfg)
    assert result["global_step"] == 1
    assert result["metrics"]["train/loss"] > 0


def test_same_seed_same_metrics(tmp_path, tiny_city):
    runs = []
    for i in range(2):
        cfg = _cfg(tmp_path / f"run{i}", tiny_city, ["trainer.max_epochs=1", "trainer.limit_train_batches=3",
                                                    "task.netvlad_init.cache=false"])
        runs.append(train(cfg)["metrics"])
    assert 0.0 <= runs[0]["test/R@1"] <= 100.0
    assert runs[0]["train/loss_epoch"] == runs[1]["train/loss_epoch"]
    assert runs[0]["val/R@1"] == runs[1]["val/R@1"]
    assert runs[0]["val/R@5"] == runs[1]["val/R@5"]


def test_resume_continues_at_the_right_epoch_and_step(tmp_path, tiny_city):
    common = ["trainer.limit_train_batches=2", "test=false"]
    first = train(_cfg(tmp_path / "a", tiny_city, common + ["trainer.max_epochs=1"]))
    assert first["global_step"] == 2 and first["epoch"] == 1
    last = Path(first["output_dir"]) / "checkpoints" / "last.ckpt"
    assert last.is_file()
    ckpt = torch.load(last, map_location="cpu", weights_only=True)  # plain data only
    assert ckpt["global_step"] == 2 and ckpt["epoch"] == 0
    assert any("VPRDataModule" in k for k in ckpt), "the negative cache (datamodule state) is checkpointed"
    second = train(_cfg(tmp_path / "b", tiny_city, common + ["trainer.max_epochs=3", f"ckpt_path={last}"]))
    assert second["global_step"] == 6 and second["epoch"] == 3
    # the resumed run logged training steps only after step 2
    rows = (Path(second["output_dir"]) / "csv" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    steps = [int(r.split(",")[header.index("step")]) for r in rows[1:] if r.split(",")[header.index("step")]]
    assert min(steps) >= 2


def test_pretrain_then_init_from(tmp_path, tiny_city):
    pre = train(_cfg(tmp_path / "pre", tiny_city, ["task=pretrain", "task.image_size=[32,32]",
                                                  "trainer.max_epochs=1", "task.datamodule.batch_size=16"],
                     base=COMMON))
    assert 0.0 <= pre["metrics"]["val/top1"] <= 1.0
    ckpt = pre["best_checkpoint"]
    assert ckpt and Path(ckpt).is_file()
    assert (Path(ckpt).parent / "backbone.pt").is_file()
    fine = train(_cfg(tmp_path / "fine", tiny_city, ["debug=fast_dev_run", f"backbone.init_from={ckpt}"]))
    assert fine["global_step"] == 1


@pytest.mark.slow
def test_ddp_spawn_two_cpu_processes(tmp_path, tiny_city):
    cmd = [sys.executable, "-m", "src.train", *TINY, "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
           "trainer.strategy=ddp_spawn", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
           "trainer.sync_batchnorm=false", "logger=tensorboard", f"paths.root_dir={tmp_path}",
           f"data.root={tiny_city}"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = next(Path(tmp_path, "logs").rglob("metrics.json"))
    result = json.loads(metrics.read_text())
    # ddp_spawn trains in the child processes: the step count is read from their checkpoint
    last = next(Path(tmp_path, "logs").rglob("last.ckpt"))
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == 2
    assert 0.0 <= result["metrics"]["test/R@1"] <= 100.0


def test_paper_pipeline_shape_on_the_city(tmp_path, tiny_city):
    """experiment=paper_synthetic: scene pretraining, then fine-tuning from its checkpoint, then test."""
    result = train(_cfg(tmp_path, tiny_city, ["experiment=paper_synthetic", "trainer.max_epochs=1",
                                              "trainer.limit_train_batches=2", "pretrain_stage.trainer.max_epochs=1",
                                              "pretrain_stage.task.image_size=[32,32]", "data.preset=tiny"]))
    assert result["pretrain"]["best_checkpoint"].endswith(".ckpt")
    assert "val/top1" in result["pretrain"]["metrics"]
    assert 0.0 <= result["metrics"]["test/R@1"] <= 100.0
