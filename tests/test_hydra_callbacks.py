"""A multirun's jobs are gathered into one combined table."""
import json

from omegaconf import OmegaConf

from src.utils.hydra_callbacks import CombineResults


def test_combined_table_from_train_and_eval_jobs(tmp_path):
    (tmp_path / "0_backbone=msgc").mkdir()
    (tmp_path / "0_backbone=msgc" / "metrics.json").write_text(json.dumps(
        {"backbone": "msgc", "data": "synthetic", "metrics": {"test/R@1": 40.0, "test/R@5": 70.5, "train/loss": 1}}))
    (tmp_path / "1_backbone=vgg16").mkdir()
    (tmp_path / "1_backbone=vgg16" / "results.json").write_text(json.dumps(
        {"model": "vgg16", "data": "pitts30k", "recall": {"R@1": 81.25, "R@5": 90.0}}))
    (tmp_path / "2_broken").mkdir()
    (tmp_path / "2_broken" / "metrics.json").write_text("{not json")
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    CombineResults().on_multirun_end(cfg)
    table = (tmp_path / "combined.md").read_text().splitlines()
    assert table[0] == "| job | model | data | R@1 | R@5 |"
    assert table[2] == "| 0_backbone=msgc | msgc | synthetic | 40.0 | 70.5 |"
    assert table[3] == "| 1_backbone=vgg16 | vgg16 | pitts30k | 81.2 | 90.0 |"
    assert len(json.loads((tmp_path / "combined.json").read_text())) == 2
