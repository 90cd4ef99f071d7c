"""Bad training inputs of review 6: each is one ``error:`` line and exit code 2, before the work it
would spoil, and a failed run leaves no run folder behind (not even one with a logger's output).

- ``debug=overfit`` with ``task=pretrain`` (its ``max_train_queries`` is fine-tuning's), and any option
  the task's data module does not take: a TypeError traceback once the data was prepared;
- ``task.netvlad_init.num_descriptors`` below ``aggregator.num_clusters``, or too few images x
  feature-map positions for k-means: a ValueError traceback after the dataset and network were built;
- an integer ``trainer.limit_val_batches`` that reaches no query: refused only after a training
  epoch, leaving the run folder with its TensorBoard events.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from src.utils.errors import DataError
from tests.reliability._cli import assert_one_line_error, run_cli

P = pytest.param


def _base(tiny_city: Path) -> list[str]:
    return ["data.preset=tiny", f"data.root={tiny_city}", "callbacks.rich_progress_bar=null",
            "callbacks.model_summary=null", "trainer.max_epochs=1"]


def _finetune(tiny_city: Path) -> list[str]:
    return _base(tiny_city) + ["task.image_size=[48,64]", "task.module.bn_images=16", "task.netvlad_init.cache=false",
                               "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40"]


def _no_run_folder(tmp_path: Path) -> None:
    runs = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.glob("logs/*/runs/*"))
    assert not runs, f"a failed run left its run folder behind: {runs}"


CONFIG_CASES = [
    P(["task=pretrain", "debug=overfit"], "debug=overfit", id="pretrain-debug-overfit"),
    P(["task=pretrain", "+task.datamodule.max_train_queries=12"], "task.datamodule: unknown option(s) "
      "max_train_queries", id="pretrain-max_train_queries"),
    P(["+task.datamodule.foo=1"], "task.datamodule: unknown option(s) foo", id="finetune-unknown-dm-option"),
    P(["task.netvlad_init.num_descriptors=32"], "task.netvlad_init.num_descriptors=32 is below aggregator.num_clusters=64",
      id="descriptors-below-K"),
]


@pytest.mark.parametrize("args,expect", CONFIG_CASES)
def test_config_errors_before_any_work(args, expect, tmp_path, tiny_city, capsys):
    base = _base(tiny_city) + ["task.image_size=[64,64]"] if "task=pretrain" in args else _finetune(tiny_city)
    code, err = run_cli("src.train", base + args, tmp_path, capsys)
    line = assert_one_line_error(code, err, expect)
    if "debug=overfit" in args:
        assert "~task.datamodule.max_train_queries" in line  # how to overfit pretraining instead
    _no_run_folder(tmp_path)


def test_debug_overfit_still_composes_for_finetune(tmp_path):
    """The check names only what pretraining lacks: fine-tuning's data module takes max_train_queries."""
    from src.training.validation import validate_train
    from tests.conftest import compose_cfg

    validate_train(compose_cfg("train", ["debug=overfit"], tmp_path))


def test_too_few_descriptors_for_kmeans_is_one_line(tmp_path, tiny_city, capsys):
    """48x64 images give the MSGC backbone 4 positions each: 10 images are 40 descriptors < 64 clusters."""
    args = _finetune(tiny_city) + ["task.netvlad_init.num_images=10"]
    code, err = run_cli("src.train", args, tmp_path, capsys)
    line = assert_one_line_error(code, err, "task.netvlad_init.num_images")
    assert "40 local descriptors" in line and "64 clusters" in line
    _no_run_folder(tmp_path)


class _Backbone(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 16, 1)

    def forward(self, x):
        return self.conv(x)


def test_cached_init_too_few_descriptors_is_a_data_error():
    from src.models.netvlad import NetVLAD
    from src.models.netvlad_init import cached_init

    loader = [torch.rand(2, 3, 2, 2)]  # 2 images x 4 positions = 8 descriptors < 16 clusters
    with pytest.raises(DataError, match=r"8 local descriptors .* 16 clusters .* task\.netvlad_init\.num_images"):
        cached_init(NetVLAD(16, 16), _Backbone(), loader, None, num_descriptors=1000, num_images=2)
    with pytest.raises(DataError, match=r"raise task\.netvlad_init\.num_descriptors to >= 16") as info:
        cached_init(NetVLAD(16, 16), _Backbone(), loader, None, num_descriptors=4, num_images=2)
    assert "\n" not in str(info.value)


def test_limit_val_batches_without_queries_fails_before_training(tmp_path, tiny_city, capsys, monkeypatch):
    """The val loader yields its 144 database images first: 1 batch of 32 reaches no query. Refused at
    the start of fit (no training step), and the run folder (TensorBoard events included) is removed."""
    from src.training.finetune_module import FinetuneModule

    steps: list[int] = []
    real_step = FinetuneModule.training_step
    monkeypatch.setattr(FinetuneModule, "training_step",
                        lambda self, batch, batch_idx: steps.append(batch_idx) or real_step(self, batch, batch_idx))
    args = _finetune(tiny_city) + ["logger=tensorboard", "trainer.limit_val_batches=1",
                                   "task.datamodule.eval_batch_size=32"]
    code, err = run_cli("src.train", args, tmp_path, capsys)
    line = assert_one_line_error(code, err, "trainer.limit_val_batches=1")
    assert "covers no query of the val split" in line
    assert steps == [], f"{len(steps)} training step(s) ran before the refusal"
    _no_run_folder(tmp_path)


# ---------------------------------------------------------------- the failed-run cleanup itself
def _run_dir(tmp_path: Path, monkeypatch) -> Path:
    from hydra.core.hydra_config import HydraConfig

    out = tmp_path / "logs" / "train" / "runs" / "2026-01-01_00-00-00_000000"
    (out / ".hydra").mkdir(parents=True)
    (out / ".hydra" / "config.yaml").write_text("{}")
    (out / "train.log").write_text("")
    hc = SimpleNamespace(runtime=SimpleNamespace(output_dir=str(out)), job=SimpleNamespace(name="train"))
    monkeypatch.setattr(HydraConfig, "get", staticmethod(lambda: hc))
    return out


def _logger_output(out: Path) -> None:
    (out / "tensorboard").mkdir()
    (out / "tensorboard" / "events.out.tfevents.1797559126.vm.19243.0").write_bytes(b"\0" * 40)
    (out / "tensorboard" / "hparams.yaml").write_text("{}")
    (out / "csv").mkdir()
    (out / "csv" / "metrics.csv").write_text("epoch,step\n")
    (out / "csv" / "hparams.yaml").write_text("{}")


def test_cleanup_removes_a_folder_with_only_this_runs_logger_output(tmp_path, monkeypatch):
    from src.utils.runtime import _drop_empty_run_dir

    started = time.time()
    out = _run_dir(tmp_path, monkeypatch)
    _logger_output(out)
    _drop_empty_run_dir(started)
    assert not out.exists()


@pytest.mark.parametrize("extra", ["checkpoints/last.ckpt", "metrics.json", "backbone.pt", "tensorboard/figure.png",
                                   "tensorboard/version_0/events.out.tfevents.1", "pretrain/.hydra/config.yaml"])
def test_cleanup_keeps_a_folder_with_checkpoints_or_results(extra, tmp_path, monkeypatch):
    from src.utils.runtime import _drop_empty_run_dir

    started = time.time()
    out = _run_dir(tmp_path, monkeypatch)
    _logger_output(out)
    (out / extra).parent.mkdir(parents=True, exist_ok=True)
    (out / extra).write_bytes(b"x")
    _drop_empty_run_dir(started)
    assert (out / extra).is_file()


def test_cleanup_keeps_an_earlier_runs_logs(tmp_path, monkeypatch):
    """A run folder reused (hydra.run.dir) with an earlier run's events: not this run's to delete."""
    from src.utils.runtime import _drop_empty_run_dir

    started = time.time()
    out = _run_dir(tmp_path, monkeypatch)
    _logger_output(out)
    old = out / "tensorboard" / "events.out.tfevents.1797559126.vm.19243.0"
    os.utime(old, (started - 3600, started - 3600))
    _drop_empty_run_dir(started)
    assert old.is_file()
    _drop_empty_run_dir()  # no start time known: only .hydra and the log may go
    assert old.is_file()


def test_cleanup_still_removes_a_folder_with_only_hydra_and_the_log(tmp_path, monkeypatch):
    from src.utils.runtime import _drop_empty_run_dir

    out = _run_dir(tmp_path, monkeypatch)
    _drop_empty_run_dir()
    assert not out.exists()
    assert out.parent.is_dir()
