"""Recall@N logged by training (validation and test) equals ``python -m src.evaluate``'s on the same
checkpoint and split: the tiny city's val split (day / sunset / night queries) and a Tokyo 24/7-style
test split built from the city's test images (12 cutouts per panorama: 12-cutout NMS, and the
day / sunset / night split of Tokyo's query numbering)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf, open_dict

from src.data.dbstruct import DbStruct, save_dbstruct
from src.evaluate import evaluate
from src.models.place_model import load_place_model
from src.retrieval.evaluation import evaluate_source
from src.train import train
from tests.conftest import compose_cfg

TINY = ["data.preset=tiny", "callbacks.rich_progress_bar=null", "callbacks.model_summary=null", "logger=csv",
        "task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40",
        "task.datamodule.eval_batch_size=64", "trainer.max_epochs=1", "trainer.limit_train_batches=2"]
NS = (1, 5, 10, 20, 25)


def _tokyo_from(source, root: Path) -> Path:
    """A Tokyo 24/7 folder (tokyo247.mat, cutouts listed as .jpg and stored as .png, queries under
    query/) whose images are the city's: 12 consecutive database images form one panorama."""
    n = len(source.db_paths) // 12 * 12
    db_names = [f"db/pano{i // 12:04d}_012_{(i % 12) * 30:03d}.jpg" for i in range(n)]
    q_names = [f"247query_v3/{i + 1:05d}.jpg" for i in range(len(source.q_paths))]  # n % 3: day, sunset, night
    for name, path in zip(db_names, source.db_paths):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).with_suffix(".png").symlink_to(path)
    for name, path in zip(q_names, source.q_paths):
        (root / "query" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "query" / name).symlink_to(path)
    save_dbstruct(DbStruct("test", db_names, source.utm_db[:n], q_names, source.utm_q, 25.0, 625.0, 100.0),
                  root / "datasets" / "tokyo247.mat")
    return root


def _eval(tmp_path: Path, name: str, overrides: list[str]) -> dict:
    cfg = compose_cfg("eval", overrides + ["image_size=[48,64]", "log_tensorboard=false",
                                           f"output={tmp_path / name}.json"], tmp_path / name)
    return evaluate(cfg)


def _logged(metrics: dict, prefix: str) -> dict[str, float]:
    return {f"R@{n}": metrics[f"{prefix}/R@{n}"] for n in NS}


def test_training_recall_is_src_evaluate_recall(tmp_path, tiny_city):
    cfg = compose_cfg("train", TINY, tmp_path / "train")
    with open_dict(cfg):
        cfg.paths.data_dir = str(tiny_city.parent.parent)
        cfg.data.root = str(tiny_city)
    tokyo = _tokyo_from(instantiate(cfg.data.splits.test), tmp_path / "tokyo247")
    with open_dict(cfg):  # the run's test split is the Tokyo-style one
        cfg.data.splits.test = OmegaConf.create({"_target_": "src.data.sources.load_tokyo247",
                                                 "mat_path": str(tokyo / "datasets" / "tokyo247.mat"),
                                                 "root": str(tokyo)})
    result = train(cfg)
    ckpt, logged = result["best_checkpoint"], result["metrics"]
    assert ckpt and Path(ckpt).is_file()

    # Tokyo-style test split: 12-cutout NMS and day/sunset/night, as src.evaluate computes them
    ev = _eval(tmp_path, "tokyo", [f"ckpt_path={ckpt}", "data=tokyo247", f"data.root={tokyo}"])
    assert ev["nms"] is True and set(ev["recall_by_condition"]) == {"day", "sunset", "night"}
    assert _logged(logged, "test") == pytest.approx(ev["recall"], abs=1e-4)
    for cond, rec in ev["recall_by_condition"].items():
        assert _logged(logged, f"test/{cond}") == pytest.approx(rec, abs=1e-4)
    # the NMS changes the ranked lists on this split (12 cutouts per panorama), and src.evaluate's recall is
    # the NMS one (whether the two recalls differ as well depends on the trained weights)
    source = instantiate(compose_cfg("eval", [f"ckpt_path={ckpt}", "data=tokyo247", f"data.root={tokyo}"],
                                     tmp_path / "x").data.splits.test)
    model = load_place_model(ckpt)
    plain, nms = (evaluate_source(model, source, image_size=(48, 64), ns=NS, use_nms=u, progress=False)
                  for u in (False, True))
    assert not np.array_equal(plain["predictions"], nms["predictions"])
    assert nms["recall"] == pytest.approx(ev["recall"], abs=1e-4)

    # the city's val split (validation during fit, on the same checkpoint: one epoch, best = it)
    ev = _eval(tmp_path, "val", [f"ckpt_path={ckpt}", "split=val", f"data.root={tiny_city}",
                                 f"paths.data_dir={tiny_city.parent.parent}", "data.preset=tiny"])
    assert ev["recall_by_condition"] and len(ev["recall_by_condition"]) >= 2
    assert _logged(logged, "val") == pytest.approx(ev["recall"], abs=1e-4)
    for cond, rec in ev["recall_by_condition"].items():
        assert _logged(logged, f"val/{cond}") == pytest.approx(rec, abs=1e-4)
