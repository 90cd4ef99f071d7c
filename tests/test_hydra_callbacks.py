"""A multirun's jobs are gathered into one combined table."""
import json

import pytest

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


def _job(root, rel, files=None):
    d = root / rel
    (d / ".hydra").mkdir(parents=True)
    for name, data in (files or {}).items():
        (d / name).write_text(json.dumps(data))
    return d


def test_nested_job_folders_are_found_and_a_job_without_results_is_named(tmp_path, capsys):
    # a path-valued override in the folder name nests the job (data.root=/abs/path)
    m = {"backbone": "msgc", "data": "synthetic", "metrics": {"test/R@1": 40.0}}
    _job(tmp_path, "0_backbone=msgc,data.root=/abs/city", {"metrics.json": m})
    job1 = _job(tmp_path, "1_backbone=alexnet,data.root=/abs/city", {"metrics.json": {**m, "backbone": "alexnet"}})
    (job1 / "pretrain").mkdir()  # a job's pretraining stage is not a job of its own
    (job1 / "pretrain" / "metrics.json").write_text(json.dumps({"backbone": "alexnet", "metrics": {}}))
    _job(tmp_path, "2_backbone=vgg16")  # failed: no metrics.json
    CombineResults().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    rows = json.loads((tmp_path / "combined.json").read_text())
    assert [r["job"] for r in rows] == ["0_backbone=msgc,data.root=/abs/city", "1_backbone=alexnet,data.root=/abs/city"]
    assert [r["backbone"] for r in rows] == ["msgc", "alexnet"]
    err = capsys.readouterr().err
    assert "2_backbone=vgg16: no results.json or metrics.json" in err


def test_no_job_with_results_is_a_warning(tmp_path, capsys):
    _job(tmp_path, "0_backbone=msgc")
    CombineResults().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    assert not (tmp_path / "combined.md").exists()
    assert "no combined.md written" in capsys.readouterr().err


def test_path_valued_overrides_stay_out_of_the_job_folder_name():
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            "backbone=alexnet", "data.root=/abs/city", "+places365_root=/abs/p365", "backbone.init_from=/a/b.ckpt",
            "ckpt_path=/a/last.ckpt", "pretrain_stage=places365", "pretrain_stage.data.root=/abs/p365"],
            return_hydra_config=True)
    name = cfg.hydra.job.override_dirname
    assert "/" not in name and name == "backbone=alexnet,pretrain_stage=places365"



@pytest.mark.parametrize("app, overrides, callbacks", [
    ("train", [], ["combine_results"]), ("eval", [], ["combine_results"]),
    ("localize", [], ["combine_localize"]), ("pdr", ["recording=x"], []), ("retrieve", [], []),
    ("crossval", [], [])])
def test_each_app_combines_only_what_its_jobs_write(app, overrides, callbacks):
    """A localize multirun also ran CombineResults (from hydra/default), which warned that every job had
    failed and no combined.md was written, right before CombineLocalize wrote it."""
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(app, overrides=overrides, return_hydra_config=True)
    assert sorted((cfg.hydra.get("callbacks") or {}).keys()) == callbacks
