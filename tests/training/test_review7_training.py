"""Review 7, training: the TensorBoard record (no step-0 copies of the final figures, the HPARAMS tab's val
figure is the best checkpoint's, one train/cache_refresh_s point per refresh), the BatchNorm
recalibration images follow seed=, and an out-of-range seed is one line before any work."""
from __future__ import annotations

import glob
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import open_dict
from PIL import Image

from src.utils.errors import DataError
from tests.conftest import compose_cfg

TINY = ["data.preset=tiny", "callbacks.rich_progress_bar=null", "callbacks.model_summary=null",
        "logger=tensorboard", "task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000",
        "task.netvlad_init.num_images=20", "task.netvlad_init.cache=false", "task.datamodule.eval_batch_size=64",
        "task.module.bn_images=16", "task.module.log_images=false"]


def _scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar point of the run's TensorBoard event files, per tag."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for f in sorted(glob.glob(str(run_dir / "tensorboard" / "events.*"))):
        ea = EventAccumulator(f, size_guidance={"scalars": 0})
        ea.Reload()
        for tag in ea.Tags()["scalars"]:
            out[tag] += [(e.step, e.value) for e in ea.Scalars(tag)]
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory, tiny_city):
    """Two epochs of three steps; a mining-cache refresh every 8 queries (2 steps of 4 queries)."""
    from src.train import train

    tmp = tmp_path_factory.mktemp("review7_run")
    cfg = compose_cfg("train", TINY + ["trainer.max_epochs=2", "trainer.limit_train_batches=3",
                                       "trainer.log_every_n_steps=1", "task.module.refresh_every=8"], tmp)
    with open_dict(cfg):
        cfg.paths.data_dir = str(tiny_city.parent.parent)
        cfg.data.root = str(tiny_city)
    result = train(cfg)
    return result, Path(result["output_dir"]), _scalars(Path(result["output_dir"]))


def test_final_figures_add_no_step_0_points_to_the_curves(run):
    """_log_final_hparams logged val/* and test/* again at step 0 (log_hyperparams(metrics=...) without a step)."""
    result, _, sc = run
    assert [s for s, _ in sc["val/R@1"]] == [2, 5]          # the two epoch ends only
    assert [s for s, _ in sc["test/R@1"]] == [6]            # the test, once
    assert all(s > 0 for tag, pts in sc.items() if tag.startswith(("val/", "test/")) for s, _ in pts)
    assert [s for s, _ in sc["hparams/test/R@1"]] == [6]
    assert sc["hparams/test/R@1"][0][1] == pytest.approx(result["metrics"]["test/R@1"])


def test_hparams_val_figure_is_the_best_checkpoints(run):
    """The HPARAMS tab paired the last epoch's val/R@1 with the best checkpoint's test/R@1."""
    result, _, sc = run
    assert result["monitor"] == "val/R@1" and result["best_checkpoint"]
    assert sc["hparams/val/R@1"] == [(6, pytest.approx(result["best_model_score"]))]
    assert result["best_model_score"] == pytest.approx(max(v for _, v in sc["val/R@1"]))
    assert not any(t.startswith("hparams/val/") and t != "hparams/val/R@1" for t in sc)


def test_cache_refresh_time_is_one_point_per_refresh(run):
    """train/cache_refresh_s was re-emitted at every logged step after a refresh."""
    result, out, sc = run
    # refreshes: each epoch start (steps 0, 3) and after 8 queries (steps 2, 5)
    assert [s for s, _ in sc["train/cache_refresh_s"]] == [0, 2, 3, 5]
    assert all(v > 0 for _, v in sc["train/cache_refresh_s"])
    saved = json.loads((out / "metrics.json").read_text())["metrics"]
    assert "train/cache_refresh_s" not in saved and "train/cache_refresh_s" not in result["metrics"]


# ------------------------------------------------------------------ BatchNorm recalibration seed ----

class _Model(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.backbone = torch.nn.Sequential(torch.nn.BatchNorm2d(3))


@pytest.fixture
def data(tmp_path):
    from src.data.datamodules import VPRDataModule
    from src.data.sources import PlaceSource

    def images(name, n, offset):
        (tmp_path / name).mkdir()
        paths = []
        for i in range(n):   # every image its own grey level: another draw of images, other statistics
            p = tmp_path / name / f"{i:03d}.png"
            Image.fromarray(np.full((8, 8, 3), offset + 9 * i, np.uint8)).save(p)
            paths.append(str(p))
        return paths

    src = PlaceSource("toy_train", images("db", 20, 10), images("q", 20, 20), np.zeros((20, 2)), np.zeros((20, 2)))
    return lambda seed: VPRDataModule({"train": src}, image_size=(8, 8), eval_batch_size=8, seed=seed)


def _recalibrated_mean(dm, n_refresh: int = 0) -> torch.Tensor:
    from src.training.finetune_module import FinetuneModule

    module = FinetuneModule(model=_Model(), model_cfg={}, optimizer=None, loss=None, data=dm, bn_images=4)
    module._n_refresh = n_refresh
    module.recalibrate_batchnorm()
    return module.model.backbone[0].running_mean.clone()


def test_finetune_recalibration_images_follow_the_seed(data):
    """FinetuneModule drew its BatchNorm images from [epoch, n_refresh] alone: seed=1 and seed=2 the same."""
    from src.training.batchnorm import recalibrate_batchnorm

    one, two = _recalibrated_mean(data(1)), _recalibrated_mean(data(2))
    assert not torch.allclose(one, two)
    assert torch.equal(one, _recalibrated_mean(data(1)))      # and the same seed, the same images
    # exactly the draw of [seed, epoch, refresh count] (a resumed run replays it from the checkpoint's count)
    model = _Model()
    recalibrate_batchnorm(model, data(2), 4, [2, 0, 3])
    assert torch.equal(_recalibrated_mean(data(2), n_refresh=3), model.backbone[0].running_mean)


# --------------------------------------------------------------------------------------- seed ----

@pytest.mark.parametrize("seed", [-1, 2**32, 1.5])
def test_a_seed_out_of_range_is_one_line_before_any_work(seed, tmp_path, capsys):
    """seed=-1 passed validate_train and crashed in seed_everything (traceback, run folder left)."""
    from src.train import main
    from src.training.validation import validate_train

    cfg = compose_cfg("train", ["data.preset=tiny", f"seed={seed}"], tmp_path)
    with pytest.raises(DataError, match=rf"^seed={seed!r}: expected an integer in \[0, 4294967295\]$"):
        validate_train(cfg)
    with pytest.raises(SystemExit) as e:
        main.__wrapped__(cfg)                                 # the CLI (cli_errors) without Hydra's own main
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err == f"error: seed={seed!r}: expected an integer in [0, 4294967295]"
    assert not (tmp_path / "data").exists()                   # before any work: no city prepared
