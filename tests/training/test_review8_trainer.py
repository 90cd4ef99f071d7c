"""Review 8, the training loop under trainer flags: the training order is reshuffled every epoch (and a
resume from a checkpoint written at an epoch's last batch trains the next epoch), ``last.ckpt`` step saves
come after that step's validation and at optimiser-step boundaries only, mining-cache refreshes run in
full precision under mixed precision, a ``total_steps`` schedule is stepped per optimiser step, and a
schedule without a length or a ``limit_*_batches`` fraction below one batch is one line before any work.

The fast tests fit a small LightningModule on the project's resumable training loader, with the run's
trainer (``make_trainer`` on the composed train config); the slow one trains on the tiny city.
"""
from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import numpy as np
import pytest
import torch
from PIL import Image
from torch.utils.data import DataLoader

from src.data.datamodules import ResumableBatchSampler, _collate_indices, _IndexDataset, _ResumableLoader
from src.training.stages import make_trainer
from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import compose_cfg
from tests.training.test_resume_best import CALLBACKS, QUIET

N, BS, SEED = 20, 4, 7  # 5 training batches per epoch


class Stop(Exception):
    """Ends a fit at the start of a given optimiser step, as a killed run would."""


class Toy(L.LightningModule):
    """One weight per training sample; records the batches of each epoch. ``val/R@1`` of a validation
    is ``scores[global_step]``."""

    def __init__(self, scores=None, stop_at: int | None = None, n: int = N, bs: int = BS):
        super().__init__()
        self.w = torch.nn.Parameter(torch.linspace(-1.0, 1.0, n))
        self.scores, self.stop_at, self.n, self.bs = dict(scores or {}), stop_at, n, bs
        self.seen: dict[int, list[list[int]]] = {}

    def on_train_batch_start(self, batch, batch_idx):
        if self.stop_at is not None and self.global_step == self.stop_at:
            raise Stop

    def training_step(self, batch, batch_idx):
        self.seen.setdefault(self.current_epoch, []).append(batch.tolist())
        return self.w[batch].pow(2).sum()

    def validation_step(self, batch, batch_idx):
        self.log("val/R@1", float(self.scores.get(self.global_step, 0.0)), batch_size=len(batch))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)

    def train_dataloader(self):
        sampler = ResumableBatchSampler(self.n, self.bs, SEED)
        return _ResumableLoader(_IndexDataset(np.arange(self.n)), batch_sampler=sampler, num_workers=0,
                                collate_fn=_collate_indices)

    def val_dataloader(self):
        return DataLoader(torch.zeros(2, 2), batch_size=2)


class StopAt(L.Callback):
    """Raises :class:`Stop` at the start of optimiser step ``step`` (tiny-city runs, through the config)."""

    def __init__(self, step: int):
        self.step = int(step)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            raise Stop


class Recorder(L.Callback):
    """Appends each training batch and each validation's val/R@1 of a tiny-city run to ``path`` (JSON lines)."""

    def __init__(self, path: str):
        self.path = path

    def _write(self, row: dict) -> None:
        import json

        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self._write({"epoch": trainer.current_epoch, "batch": batch.tolist()})

    def on_validation_end(self, trainer, pl_module):
        if not trainer.sanity_checking:
            self._write({"step": trainer.global_step, "val": float(trainer.callback_metrics["val/R@1"])})


def _trainer(tmp_path: Path, *extra: str) -> L.Trainer:
    cfg = compose_cfg("train", QUIET + CALLBACKS + ["trainer.num_sanity_val_steps=0", *extra], tmp_path)
    return make_trainer(cfg)[0]


def _order(epoch: int) -> list[list[int]]:
    s = ResumableBatchSampler(N, BS, SEED)
    s.set_epoch(epoch)
    return list(iter(s))


# ------------------------------------------------------------------ bug 1: the order of each epoch ----

def test_every_epoch_has_its_own_order(tmp_path):
    """Lightning calls set_epoch on loader.batch_sampler.sampler only: every epoch had epoch 0's batches."""
    toy = Toy()
    _trainer(tmp_path, "trainer.max_epochs=3", "trainer.limit_val_batches=0").fit(toy)
    assert [toy.seen[e] for e in range(3)] == [_order(0), _order(1), _order(2)]
    assert toy.seen[0] != toy.seen[1] != toy.seen[2]
    assert sorted(sum(toy.seen[1], [])) == list(range(N))  # a permutation of the training samples


def test_resume_from_a_checkpoint_at_an_epochs_last_batch_trains_the_next_epoch(tmp_path):
    """A checkpoint written in on_train_batch_end of an epoch's last batch (Lightning's ModelCheckpoint
    every_n_train_steps): the resumed epoch had no batch at all (the sampler stayed at epoch 0's end)."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    def trainer(*callbacks):
        return L.Trainer(max_epochs=2, limit_val_batches=0, logger=False, enable_progress_bar=False,
                         enable_model_summary=False, callbacks=list(callbacks), default_root_dir=tmp_path,
                         enable_checkpointing=bool(callbacks))

    ref = Toy()
    trainer().fit(ref)
    at_last_batch = ModelCheckpoint(dirpath=tmp_path, filename="s{step}", every_n_train_steps=5, save_top_k=-1,
                                    save_on_train_epoch_end=False, auto_insert_metric_name=False)
    trainer(at_last_batch).fit(Toy())
    ckpt = tmp_path / "s5.ckpt"
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert state["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [{"epoch": 0, "batches_done": 5}]
    resumed = Toy()
    trainer().fit(resumed, ckpt_path=str(ckpt))
    assert resumed.seen == {1: ref.seen[1]} and ref.seen[1] == _order(1)


# ------------------------------------------------------------------ bug 2: step save after its validation ----

def _best(trainer: L.Trainer) -> tuple[float, int]:
    mc = trainer.checkpoint_callback
    step = torch.load(mc.best_model_path, map_location="cpu", weights_only=True)["global_step"]
    return float(mc.best_model_score), step


def test_a_resumed_run_keeps_the_validation_of_its_last_step_save(tmp_path):
    """val_check_interval=2 with last.ckpt every 2 steps: last.ckpt was written before step 2's validation,
    the resumed run skipped it and chose another best checkpoint than the uninterrupted run."""
    args = ("trainer.max_epochs=1", "+trainer.val_check_interval=2", "callbacks.last_checkpoint.every_n_train_steps=2")
    scores = {2: 3.0, 4: 1.0}  # validations after steps 2 and 4 (an int val_check_interval: none at the epoch end)
    ref_trainer, ref = _trainer(tmp_path / "ref", *args), Toy(scores)
    ref_trainer.fit(ref)
    assert _best(ref_trainer) == (3.0, 2)

    with pytest.raises(Stop):
        _trainer(tmp_path / "run", *args).fit(Toy(scores, stop_at=3))
    last = tmp_path / "run" / "out" / "checkpoints" / "last.ckpt"
    state = torch.load(last, map_location="cpu", weights_only=True)
    mc = next(v for k, v in state["callbacks"].items() if k.startswith("ModelCheckpoint"))
    assert state["global_step"] == 2 and float(mc["best_model_score"]) == 3.0  # it holds step 2's validation

    trainer, resumed = _trainer(tmp_path / "run", *args, f"ckpt_path={last}"), Toy(scores)
    trainer.fit(resumed, ckpt_path=str(last))
    assert sum(resumed.seen.values(), []) == ref.seen[0][2:]  # batches 2-4, as the uninterrupted run
    assert _best(trainer) == (3.0, 2)
    assert torch.equal(resumed.w, ref.w)


# ------------------------------------------------------------------ bug 3: gradient accumulation ----

class SavedAt(L.Callback):
    """(global_step, sampler batches done) of every full checkpoint (last.ckpt)."""

    def __init__(self):
        self.saves: list[tuple[int, int]] = []

    def on_save_checkpoint(self, trainer, pl_module, checkpoint):
        loader = checkpoint["loops"]["fit_loop"]["state_dict"]["combined_loader"]
        self.saves.append((checkpoint["global_step"], loader[0]["batches_done"]))


def test_last_ckpt_is_written_at_optimiser_step_boundaries_only(tmp_path):
    """accumulate_grad_batches=2: last.ckpt was written after the first micro-batch (global_step 0, 1 batch
    done), and after a resume at the first micro-batch of the next window; a resume from it lost a batch."""
    args = ["trainer.max_epochs=1", "+trainer.accumulate_grad_batches=2", "trainer.limit_val_batches=0",
            "callbacks.model_checkpoint=null", "callbacks.last_checkpoint.every_n_train_steps=1"]

    def trainer(root, *extra):
        cfg = compose_cfg("train", QUIET + CALLBACKS + args + list(extra), root)
        rec = SavedAt()
        return make_trainer(cfg, extra_callbacks=[rec])[0], rec

    (ref_trainer, ref_saves), ref = trainer(tmp_path / "ref"), Toy(n=12, bs=2)  # 6 micro-batches, 3 steps
    ref_trainer.fit(ref)
    assert ref_saves.saves == [(1, 2), (2, 4), (3, 6)]  # the last one at the epoch end

    (killed, saves) = trainer(tmp_path / "run")
    with pytest.raises(Stop):
        killed.fit(Toy(n=12, bs=2, stop_at=1))  # stops at the start of micro-batch 3 (step 1 done)
    assert saves.saves == [(1, 2)]
    last = tmp_path / "run" / "out" / "checkpoints" / "last.ckpt"
    (resumed_trainer, saves), resumed = trainer(tmp_path / "run", f"ckpt_path={last}"), Toy(n=12, bs=2)
    resumed_trainer.fit(resumed, ckpt_path=str(last))
    assert saves.saves == [(2, 4), (3, 6)]
    assert sum(resumed.seen.values(), []) == ref.seen[0][2:]
    assert torch.equal(resumed.w, ref.w)


# ------------------------------------------------------------------ bug 4: refreshes in full precision ----

class _Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.backbone = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3), torch.nn.BatchNorm2d(8), torch.nn.ReLU())
        self.head = torch.nn.Linear(8, 4)

    def forward(self, x):
        return self.head(self.backbone(x).mean((2, 3)))


@pytest.fixture
def toy_data(tmp_path):
    """A 12 + 12 image training split of random 8x8 images."""
    from src.data.datamodules import VPRDataModule
    from src.data.sources import PlaceSource

    rng = np.random.default_rng(0)

    def images(name):
        (tmp_path / name).mkdir()
        paths = [str(tmp_path / name / f"{i:02d}.png") for i in range(12)]
        for p in paths:
            Image.fromarray(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)).save(p)
        return paths

    src = PlaceSource("toy_train", images("db"), images("q"), np.zeros((12, 2)), np.zeros((12, 2)))
    return VPRDataModule({"train": src}, image_size=(8, 8), eval_batch_size=6)


def test_a_refresh_under_autocast_gives_the_full_precision_cache(toy_data):
    """precision=bf16-mixed / 16-mixed: Lightning runs training_step -- the mid-epoch refresh and the replay
    after a resume -- under autocast, the epoch-start refresh outside it; a resumed run rebuilt another cache."""
    from src.training.finetune_module import FinetuneModule

    torch.manual_seed(0)
    module = FinetuneModule(model=_Net(), model_cfg={}, optimizer=None, loss=None, data=toy_data, bn_images=8)
    bn = module.model.backbone[1]
    module.refresh_cache()
    cache, mean = module._cache.copy(), bn.running_mean.clone()
    module._n_refresh = 0  # the same recalibration images
    with torch.autocast("cpu", dtype=torch.bfloat16):
        module.refresh_cache()
    assert module._cache.dtype == np.float32
    assert np.array_equal(module._cache, cache)
    assert torch.equal(bn.running_mean, mean)


# ------------------------------------------------------------------ bugs 5-7: the schedule's length ----

def _module(scheduler, **kw):
    from tests.training.test_finetune_groups import _module as module

    m = module(**kw)
    m.scheduler_factory = scheduler
    return m


def test_a_total_steps_schedule_is_stepped_per_optimiser_step():
    """OneCycleLR got total_steps = the optimiser steps but was stepped per epoch (the lr stayed in warm-up)."""
    from src.training.optim import make_scheduler

    m = _module(partial(torch.optim.lr_scheduler.OneCycleLR, max_lr=1e-3))
    m._trainer = SimpleNamespace(estimated_stepping_batches=10)
    conf = m.configure_optimizers()
    assert conf["lr_scheduler"]["interval"] == "step" and conf["lr_scheduler"]["scheduler"].total_steps == 10
    # a schedule without total_steps stays per epoch; make_scheduler says which
    assert _module(partial(torch.optim.lr_scheduler.StepLR, step_size=2)).configure_optimizers()[
        "lr_scheduler"]["interval"] == "epoch"
    m = _module(partial(make_scheduler, name="step"))
    m._trainer = SimpleNamespace(estimated_stepping_batches=10)
    assert m.configure_optimizers()["lr_scheduler"]["interval"] == "epoch"
    # asked to step it per epoch: one line, not a schedule that hardly moves
    m = _module(partial(torch.optim.lr_scheduler.OneCycleLR, max_lr=1e-3), scheduler_interval="epoch")
    m._trainer = SimpleNamespace(estimated_stepping_batches=10)
    with pytest.raises(DataError, match=r"^task.module.scheduler_interval=epoch: .* must be stepped per step"):
        m.configure_optimizers()


def test_a_per_step_schedule_of_an_unbounded_run_is_one_line(tmp_path):
    """trainer.max_epochs=-1 (no max_steps) with the cosine schedule: OverflowError (int(inf)) after the data
    preparation and the k-means init."""
    from src.training.optim import make_scheduler

    cosine = ["task.module.scheduler._target_=src.training.optim.make_scheduler", "+task.module.scheduler.name=cosine"]
    cfg = compose_cfg("train", ["data.preset=tiny", "trainer.max_epochs=-1", *cosine], tmp_path)
    with pytest.raises(DataError, match=r"^task.module.scheduler \(name=cosine\) is stepped over the run's optimiser "
                                        r"steps, but trainer.max_epochs=-1 without trainer.max_steps sets no end"):
        validate_train(cfg)
    onecycle = ["task.module.scheduler._target_=torch.optim.lr_scheduler.OneCycleLR",
                "+task.module.scheduler.max_lr=0.1", "~task.module.scheduler.step_size", "~task.module.scheduler.gamma"]
    with pytest.raises(DataError, match=r"^task.module.scheduler \(OneCycleLR\)"):
        validate_train(compose_cfg("train", ["data.preset=tiny", "trainer.max_epochs=-1", *onecycle], tmp_path))
    validate_train(compose_cfg("train", ["data.preset=tiny", "trainer.max_epochs=-1", "+trainer.max_steps=8", *cosine],
                               tmp_path))
    validate_train(compose_cfg("train", ["data.preset=tiny", "trainer.max_epochs=-1"], tmp_path))  # StepLR: per epoch
    # the module itself: one line too, and an epoch schedule needs no step count
    m = _module(partial(make_scheduler, name="cosine"))
    m._trainer = SimpleNamespace(estimated_stepping_batches=math.inf)
    with pytest.raises(DataError, match="needs the run's number of optimiser steps, but the run has no end"):
        m.configure_optimizers()
    m = _module(partial(make_scheduler, name="step"))
    m._trainer = SimpleNamespace(estimated_stepping_batches=math.inf)
    assert m.configure_optimizers()["lr_scheduler"]["interval"] == "epoch"


def test_pretrain_cosine_needs_a_length_in_epochs(tmp_path):
    """task=pretrain with trainer.max_epochs=-1 +trainer.max_steps=N: CosineAnnealingLR(T_max=-1) alternated
    the lr between 0 and its base value every epoch."""
    base = ["task=pretrain", "data.preset=tiny"]
    cfg = compose_cfg("train", base + ["trainer.max_epochs=-1", "+trainer.max_steps=12"], tmp_path)
    with pytest.raises(DataError, match=r"^task.module.scheduler.T_max=-1 \(from \$\{trainer.max_epochs\}\): the "
                                        r"cosine schedule needs a length of >= 1 epoch"):
        validate_train(cfg)
    validate_train(compose_cfg("train", base + ["trainer.max_epochs=-1", "+trainer.max_steps=12",
                                                "task.module.scheduler.T_max=4"], tmp_path))
    validate_train(compose_cfg("train", base, tmp_path))  # the default: T_max = max_epochs = 30
    # the stage before fine-tuning: its T_max is its own trainer's max_epochs
    stage = ["data.preset=tiny", "pretrain_stage=scenes"]
    validate_train(compose_cfg("train", stage + ["trainer.max_epochs=-1", "+trainer.max_steps=12"], tmp_path))
    with pytest.raises(DataError, match=r"^pretrain_stage.task.module.scheduler.T_max=-1"):
        validate_train(compose_cfg("train", stage + ["pretrain_stage.trainer.max_epochs=-1"], tmp_path))


# ------------------------------------------------------------------ bug 8: a limit below one batch ----

@pytest.mark.parametrize("limit, message", [
    ("trainer.limit_train_batches=0.1", r"^trainer.limit_train_batches=0.1 covers less than one of the 5 train "
                                        r"batches \(18 training queries in batches of 4\): use at least 0.2"),
    ("trainer.limit_val_batches=0.1", r"^trainer.limit_val_batches=0.1 covers less than one of the 3 val batches "
                                      r"\(156 val images in batches of 64\): use at least 0.3334")])
def test_a_limit_fraction_below_one_batch_is_one_line_before_the_kmeans_init(tmp_path, tiny_city, capsys, limit,
                                                                             message):
    """Lightning refuses it inside fit: a MisconfigurationException traceback after the k-means init."""
    from src.training.pipeline import run
    from tests.training.test_train_e2e import _cfg

    with pytest.raises(DataError, match=message):
        run(_cfg(tmp_path, tiny_city, [limit]))
    assert "k-means" not in capsys.readouterr().out
    assert not list(tmp_path.rglob("*.ckpt"))


def test_a_flag_lightning_rejects_inside_fit_is_one_line(tmp_path):
    """The refusals Lightning makes only once fit has started (under DDP the per-process batch counts are
    smaller than the ones checked before the k-means init) are one line, as at the Trainer's construction."""
    from src.training.pipeline import lightning_errors

    trainer = _trainer(tmp_path, "trainer.max_epochs=1", "trainer.limit_train_batches=0.1")
    with pytest.raises(DataError, match=r"^trainer: You requested to check 0.1 of the `train_dataloader` but "
                                        r"0.1 \* 5 < 1\. .*Try at least `limit_train_batches=0.2`$"):
        with lightning_errors():
            trainer.fit(Toy())


# ------------------------------------------------------------------ the tiny city ----

def _rows(path: Path) -> tuple[dict[int, list], list[tuple[int, float]]]:
    import json

    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.is_file() else []
    batches: dict[int, list] = {}
    for r in rows:
        if "batch" in r:
            batches.setdefault(r["epoch"], []).append(r["batch"])
    return batches, [(r["step"], r["val"]) for r in rows if "val" in r]


@pytest.mark.slow  # three short training runs on the tiny city (~35 s; minutes on a loaded 2-core machine)
def test_tiny_city_bf16_mid_epoch_resume_equals_the_uninterrupted_run(tmp_path, tiny_city):
    """precision=bf16-mixed, a validation every 2 steps, last.ckpt every 2 steps, a mining-cache refresh at each
    epoch start and after 12 queries (step 3), 2 epochs; stopped at the start of step 3 and resumed from last.ckpt
    (written after step 2's validation, with the epoch-start cache to replay): the same batches (a new order in
    epoch 1), the same validations, best checkpoint, test figures and final weights."""
    from src.train import train
    from tests.training.test_train_e2e import _cfg

    me = "tests.training.test_review8_trainer"
    args = ["trainer.max_epochs=2", "trainer.precision=bf16-mixed", "+trainer.val_check_interval=2",
            "callbacks.last_checkpoint.every_n_train_steps=2", "callbacks.early_stopping=null",
            "task.netvlad_init.cache=false", "task.module.bn_images=16", "task.module.refresh_every=12",
            "task.module.log_images=false", "task.module.optimizer.lr=0.05", f"+callbacks.rec._target_={me}.Recorder"]

    def run(root: Path, *extra: str):
        return train(_cfg(root, tiny_city, args + [f"+callbacks.rec.path={root / 'rec.jsonl'}", *extra]))

    ref = run(tmp_path / "ref")
    with pytest.raises(Stop):  # at the start of step 3 (batch 3 is recorded: the recorder runs first)
        run(tmp_path / "run", f"+callbacks.stop._target_={me}.StopAt", "+callbacks.stop.step=3")
    last = tmp_path / "run" / "out" / "checkpoints" / "last.ckpt"
    state = torch.load(last, map_location="cpu", weights_only=True)
    mc = next(v for k, v in state["callbacks"].items() if k.startswith("ModelCheckpoint"))
    assert state["global_step"] == 2 and "mining_refresh" in state
    assert mc["best_model_score"] is not None  # written after step 2's validation
    (tmp_path / "run" / "rec.jsonl").rename(tmp_path / "run" / "first.jsonl")
    resumed = run(tmp_path / "run", f"ckpt_path={last}")

    ref_batches, ref_vals = _rows(tmp_path / "ref" / "rec.jsonl")
    first_batches, first_vals = _rows(tmp_path / "run" / "first.jsonl")
    batches, vals = _rows(tmp_path / "run" / "rec.jsonl")
    assert len(ref_batches[0]) == len(ref_batches[1]) == 5 and ref_batches[0] != ref_batches[1]
    assert [s for s, _ in ref_vals] == [2, 4, 7, 9]  # every 2 batches of each epoch
    assert first_vals + vals == ref_vals                      # step 2's validation is not skipped
    assert first_batches[0][:2] + batches[0] == ref_batches[0] and batches[1] == ref_batches[1]
    assert resumed["best_model_score"] == ref["best_model_score"]
    steps = [torch.load(r["best_checkpoint"], map_location="cpu", weights_only=True)["global_step"]
             for r in (ref, resumed)]
    assert steps[0] == steps[1]
    assert {k: v for k, v in resumed["metrics"].items() if k.startswith("test/")} == \
           {k: v for k, v in ref["metrics"].items() if k.startswith("test/")}
    a = torch.load(Path(ref["output_dir"]) / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    b = torch.load(last, map_location="cpu", weights_only=True)
    assert a["global_step"] == b["global_step"] == 10
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
