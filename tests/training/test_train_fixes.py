"""Smoke-test debug modes, up-front config checks, resume without a meaningless before-fit test,
and the README's TensorBoard tags (tiny synthetic city, a few steps each)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from src.train import train
from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import REPO, compose_cfg
from tests.training.test_train_e2e import COMMON, TINY, _cfg


def _cli(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    base = [o for o in COMMON if not o.startswith("data.")]
    cmd = [sys.executable, "-m", "src.train", *base, f"paths.root_dir={tmp_path}", *overrides]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)


def _one_line_error(proc: subprocess.CompletedProcess, tmp_path: Path) -> str:
    assert proc.returncode == 2, proc.stderr[-3000:]
    err = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("error: "), proc.stderr[-3000:]
    runs = [p for p in (tmp_path / "logs").rglob("*") if p.is_dir() and p.parent.name == "runs"]
    assert runs == [], f"a failed run left its folder: {runs}"
    return err[0]


def test_fast_dev_run_with_a_pretraining_stage(tmp_path, tiny_city):
    """fast_dev_run saves no best checkpoint: fine-tuning starts from the stage's backbone.pt."""
    result = train(_cfg(tmp_path, tiny_city, ["debug=fast_dev_run", "pretrain_stage=scenes",
                                             "pretrain_stage.task.image_size=[32,32]",
                                             "pretrain_stage.task.datamodule.batch_size=16"]))
    weights = result["pretrain"]["backbone_weights"]
    assert result["pretrain"]["best_checkpoint"] is None
    assert weights.endswith("pretrain/checkpoints/backbone.pt") and Path(weights).is_file()
    assert result["global_step"] == 1 and result["metrics"]["train/loss"] > 0


def test_overfit_debug_mode_completes(tmp_path, tiny_city):
    """overfit_batches limits validation to database images (no val/R@N): no early-stopping crash."""
    # (it crashed at the end of the first epoch; 3 batches of 32 < the tiny city's 144 val database images)
    result = train(_cfg(tmp_path, tiny_city, ["debug=overfit", "trainer.max_epochs=1",
                                             "task.datamodule.eval_batch_size=32"]))
    assert result["epoch"] == 1 and result["global_step"] == 3
    assert result["metrics"]["train/loss"] >= 0.0 and "test/R@1" in result["metrics"]


def test_finetune_on_data_without_a_train_split_is_one_line(tmp_path):
    proc = _cli(tmp_path, "data=tokyo247", f"data.root={tmp_path / 'tokyo'}")
    line = _one_line_error(proc, tmp_path)
    assert "data=tokyo247 has no train split" in line and "test" in line


def test_recall_ns_must_hold_the_monitored_n(tmp_path, tiny_city):
    proc = _cli(tmp_path, "data.preset=tiny", f"data.root={tiny_city}", "task.module.recall_ns=[1,10]")
    line = _one_line_error(proc, tmp_path)
    assert "task.module.recall_ns=[1, 10] has no 5" in line and "callbacks.early_stopping.monitor=val/R@5" in line
    cfg = compose_cfg("train", TINY + ["task.module.recall_ns=[1,5]", "task.monitor=val/night/R@20"], tmp_path)
    with pytest.raises(DataError, match="has no 20, but task.monitor=val/night/R@20"):
        validate_train(cfg)
    validate_train(compose_cfg("train", TINY + ["task.module.recall_ns=[1,5]"], tmp_path))  # R@1, R@5 monitored


def test_resume_carries_the_before_fit_figures_instead_of_testing_again(tmp_path, tiny_city):
    common = ["trainer.limit_train_batches=2", "test=false", "test_before_fit=true", "callbacks.early_stopping=null"]
    first = train(_cfg(tmp_path / "a", tiny_city, common + ["trainer.max_epochs=1"]))
    assert first["untrained_metrics"] and first["before_fit"] == "tested in this run"
    last = Path(first["output_dir"]) / "checkpoints" / "last.ckpt"
    second = train(_cfg(tmp_path / "b", tiny_city, common + ["trainer.max_epochs=2", f"ckpt_path={last}"]))
    assert second["epoch"] == 2
    assert second["untrained_metrics"] == first["untrained_metrics"]
    assert second["before_fit"].startswith("carried from the interrupted run")
    # a checkpoint without them (an older run): say so, report no figures under that label
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    ckpt["callbacks"] = {k: v for k, v in ckpt["callbacks"].items() if "BeforeFitMetrics" not in str(k)}
    old = last.parent / "old" / "checkpoints" / "last.ckpt"
    old.parent.mkdir(parents=True)
    torch.save(ckpt, old)
    # (max_epochs=1: the checkpoint's epoch is done, nothing left to fit; the checkpoint is still restored)
    third = train(_cfg(tmp_path / "c", tiny_city, common + ["trainer.max_epochs=1", f"ckpt_path={old}"]))
    assert third["untrained_metrics"] == {} and third["pretrained_metrics"] == {}
    assert third["before_fit"].startswith("not available")


def test_tensorboard_scalar_train_loss_is_logged(tmp_path, tiny_city):
    """README: the TensorBoard scalar is train/loss (next to Lightning's train/loss_step / _epoch)."""
    base = [c for c in TINY if c != "logger=csv"]
    result = train(_cfg(tmp_path, tiny_city, ["trainer.max_epochs=1", "trainer.limit_train_batches=2", "test=false",
                                             "logger=tensorboard", "trainer.log_every_n_steps=1"], base=base))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = next(Path(result["output_dir"]).rglob("events.out.tfevents.*"))
    acc = EventAccumulator(str(events.parent))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/loss", "train/loss_step", "train/loss_epoch"} <= tags
    assert [e.value for e in acc.Scalars("train/loss")] == [e.value for e in acc.Scalars("train/loss_epoch")]
