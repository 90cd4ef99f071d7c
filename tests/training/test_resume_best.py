"""``last.ckpt`` names the best checkpoint on disk (its ModelCheckpoint state is the epoch's, not the one
before), a resume from a ``last.ckpt`` whose best is missing goes on with one warning, and without a
checkpoint callback (``callbacks=none``) no checkpoint is written (not Lightning's default one).

The fast tests fit a two-parameter LightningModule with the run's trainer (``make_trainer`` on the
composed train config); the slow ones train on the tiny city.
"""
from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import open_dict
from torch.utils.data import DataLoader

from src.training.checkpointing import LastCheckpoint
from src.training.stages import make_trainer
from tests.conftest import compose_cfg

QUIET = ["logger=csv", "+trainer.enable_progress_bar=false", "+trainer.enable_model_summary=false"]
CALLBACKS = ["callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "callbacks.early_stopping=null",
             "callbacks.lr_monitor=null"]


class Scored(L.LightningModule):
    """Logs ``val/R@1`` = ``scores[epoch]`` (the finetune task's monitor)."""

    def __init__(self, scores):
        super().__init__()
        self.scores = list(scores)
        self.layer = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        return self.layer(batch).pow(2).mean()

    def validation_step(self, batch, batch_idx):
        self.log("val/R@1", float(self.scores[self.current_epoch]), batch_size=len(batch))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)

    def train_dataloader(self):
        return DataLoader(torch.randn(8, 2, generator=torch.Generator().manual_seed(0)), batch_size=2)

    def val_dataloader(self):
        return DataLoader(torch.zeros(2, 2), batch_size=2)


def _trainer(tmp_path: Path, *extra: str) -> L.Trainer:
    cfg = compose_cfg("train", QUIET + ([] if "callbacks=none" in extra else CALLBACKS) + list(extra), tmp_path)
    return make_trainer(cfg)[0]


def _mc_state(ckpt: Path) -> dict:
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    return next(v for k, v in state["callbacks"].items() if k.startswith("ModelCheckpoint"))


def test_last_ckpt_names_the_epochs_best_checkpoint(tmp_path):
    """Each epoch is a new best (save_top_k=1 deletes epoch_000): last.ckpt was one epoch behind."""
    trainer = _trainer(tmp_path, "trainer.max_epochs=2", "callbacks.last_checkpoint.every_n_train_steps=3")
    trainer.fit(Scored([1.0, 2.0]))
    folder = tmp_path / "out" / "checkpoints"
    assert sorted(p.name for p in folder.glob("*.ckpt")) == ["epoch_001.ckpt", "last.ckpt"]
    mc = _mc_state(folder / "last.ckpt")
    assert Path(mc["best_model_path"]).name == "epoch_001.ckpt" and Path(mc["best_model_path"]).is_file()
    assert float(mc["best_model_score"]) == 2.0
    assert list(mc["best_k_models"]) == [mc["best_model_path"]]
    assert isinstance(trainer.callbacks[-1], LastCheckpoint)  # after the ModelCheckpoint


def test_step_interval_saves_still_happen(tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(LastCheckpoint, "save", lambda self, trainer: saved.append(trainer.global_step))
    trainer = _trainer(tmp_path, "trainer.max_epochs=2", "callbacks.last_checkpoint.every_n_train_steps=3")
    trainer.fit(Scored([1.0, 2.0]))
    assert saved == [3, 4, 6, 8]  # steps 3 and 6, epoch ends at 4 and 8


def test_resume_from_a_last_ckpt_whose_best_is_missing(tmp_path, capsys):
    """A last.ckpt naming a deleted best (written before the fix, or the file removed): one warning, and
    the epochs after the resume choose a new best instead of a FileNotFoundError at the test."""
    first = _trainer(tmp_path, "trainer.max_epochs=1")
    first.fit(Scored([2.0, 1.0]))
    folder = tmp_path / "out" / "checkpoints"
    (folder / "epoch_000.ckpt").unlink()
    last = folder / "last.ckpt"
    resumed = _trainer(tmp_path, "trainer.max_epochs=2", f"ckpt_path={last}")
    resumed.fit(Scored([2.0, 1.0]), ckpt_path=str(last))  # epoch 1 scores less than the missing epoch 0
    err = capsys.readouterr().err
    assert err.count("[warn]") == 1 and "epoch_000.ckpt, is missing" in err
    mc = resumed.checkpoint_callback
    assert isinstance(mc, ModelCheckpoint)
    assert Path(mc.best_model_path).name == "epoch_001.ckpt" and Path(mc.best_model_path).is_file()
    assert float(mc.best_model_score) == 1.0
    assert Path(_mc_state(last)["best_model_path"]).name == "epoch_001.ckpt"


def test_a_best_checkpoint_missing_at_the_end_is_one_warning(tmp_path, capsys):
    from src.training.pipeline import _best_checkpoint

    trainer = _trainer(tmp_path, "trainer.max_epochs=1")
    trainer.fit(Scored([1.0]))
    assert _best_checkpoint(trainer) == trainer.checkpoint_callback.best_model_path
    Path(trainer.checkpoint_callback.best_model_path).unlink()
    assert _best_checkpoint(trainer) is None
    assert "[warn] the best checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [["callbacks=none"], ["callbacks.model_checkpoint=null",
                                                        "callbacks.last_checkpoint=null"]])
def test_no_checkpoint_callback_writes_no_checkpoint(tmp_path, extra):
    from src.training.pipeline import _best_checkpoint

    trainer = _trainer(tmp_path, "trainer.max_epochs=1", *extra)
    assert trainer.checkpoint_callbacks == []
    trainer.fit(Scored([1.0]))
    assert list(tmp_path.rglob("*.ckpt")) == []
    assert _best_checkpoint(trainer) is None


def test_overfit_keeps_last_ckpt_only(tmp_path):
    """debug=overfit turns the best checkpoint off: last.ckpt only, no Lightning default ModelCheckpoint."""
    trainer = _trainer(tmp_path, "debug=overfit", "trainer.max_epochs=1")
    assert [type(cb) for cb in trainer.checkpoint_callbacks] == [LastCheckpoint]
    trainer.fit(Scored([1.0]))
    assert [p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.ckpt")] == ["out/checkpoints/last.ckpt"]


# --- the tiny city -------------------------------------------------------------------------------------------

TINY = ["data.preset=tiny", "task.module.log_images=false", "task.image_size=[48,64]",
        "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40", "task.netvlad_init.cache=false",
        "task.datamodule.eval_batch_size=64", "task.module.bn_images=16", "trainer.limit_train_batches=2"]


def _train(tmp_path: Path, tiny_city: Path, extra: list[str]) -> dict:
    from src.train import train

    cfg = compose_cfg("train", TINY + ([] if "callbacks=none" in extra else CALLBACKS) + extra, tmp_path)
    with open_dict(cfg):
        cfg.paths.data_dir = str(tiny_city.parent.parent)
        cfg.data.root = str(tiny_city)
    return train(cfg)


@pytest.mark.slow  # two short training runs on the tiny city (~40 s)
def test_tiny_city_last_ckpt_and_metrics_name_the_same_best(tmp_path, tiny_city):
    result = _train(tmp_path / "run", tiny_city, ["logger=csv", "trainer.max_epochs=2"])
    best = Path(result["best_checkpoint"])
    assert best.is_file()
    assert json.loads((Path(result["output_dir"]) / "metrics.json").read_text())["best_checkpoint"] == str(best)
    mc = _mc_state(best.parent / "last.ckpt")
    assert mc["best_model_path"] == str(best) and float(mc["best_model_score"]) == result["best_model_score"]
    assert sorted(p.name for p in best.parent.glob("*.ckpt")) == sorted([best.name, "last.ckpt"])

    none = _train(tmp_path / "none", tiny_city, ["callbacks=none", "logger=tensorboard", "trainer.max_epochs=1"])
    assert none["best_checkpoint"] is None and none["monitor"] is None
    assert list((tmp_path / "none").rglob("*.ckpt")) == []
    assert "test/R@1" in none["metrics"]
