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


def test_eval_jobs_of_other_checkpoints_name_them(tmp_path):
    """``src.evaluate -m ckpt_path=A,B``: the job names leave the checkpoint out, so both rows read
    ``0_`` / ``1_`` with the same model; the checkpoint column tells them apart."""
    for i, ck in enumerate(["/ck/a.ckpt", "/ck/b.ckpt"]):
        (tmp_path / f"{i}_data=x").mkdir()
        (tmp_path / f"{i}_data=x" / "results.json").write_text(json.dumps(
            {"model": "msgc", "checkpoint": ck, "data": "x", "recall": {"R@1": 10.0 + i}}))
    CombineResults().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    table = (tmp_path / "combined.md").read_text().splitlines()
    assert table[0] == "| job | model | checkpoint | data | R@1 |"
    assert table[2:] == ["| 0_data=x | msgc | /ck/a.ckpt | x | 10.0 |", "| 1_data=x | msgc | /ck/b.ckpt | x | 11.0 |"]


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


def _bump(path, ns):
    """Set ``path``'s modification time ``ns`` nanoseconds later (a rewrite, whatever the clock's tick)."""
    import os

    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + ns))


def test_a_rerun_into_the_same_sweep_dir_combines_only_its_own_jobs(tmp_path, capsys):
    """A second multirun into the same hydra.sweep.dir: the first run's job folders stay there; they and a
    result file this run's job did not rewrite are left out of combined.md, each named in a warning."""
    row = {"model": "msgc", "data": "synthetic", "recall": {"R@1": 10.0}}
    jobs = [_job(tmp_path, f"{i}_x", {"results.json": {**row, "recall": {"R@1": 10.0 + i}}}) for i in range(3)]
    for j in jobs:
        (j / ".hydra" / "config.yaml").write_text("a: 1\n")
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    cb = CombineResults()
    cb.on_multirun_start(cfg)
    # this run: job 0 reruns in its old folder; job 2 starts there too but fails before writing results.json;
    # job 3 is new; job 1 is not part of this run (the folder is the earlier run's)
    (jobs[0] / ".hydra" / "config.yaml").write_text("a: 2\n")
    (jobs[0] / "results.json").write_text(json.dumps({**row, "recall": {"R@1": 50.0}}))
    _bump(jobs[0] / ".hydra" / "config.yaml", 10**9)
    _bump(jobs[0] / "results.json", 2 * 10**9)
    (jobs[2] / ".hydra" / "config.yaml").write_text("a: 2\n")
    _bump(jobs[2] / ".hydra" / "config.yaml", 10**9)
    _job(tmp_path, "3_x", {"results.json": {**row, "recall": {"R@1": 60.0}}})
    cb.on_multirun_end(cfg)
    rows = json.loads((tmp_path / "combined.json").read_text())
    assert [(r["job"], r["recall"]["R@1"]) for r in rows] == [("0_x", 50.0), ("3_x", 60.0)]
    cap = capsys.readouterr()
    assert "Combined results of 2 jobs" in cap.out
    assert "not this one's (1_x)" in cap.err and "multirun job 2_x: no results.json" in cap.err


def test_rerun_warnings_name_the_stale_folder_and_the_stale_result(tmp_path, capsys):
    row = {"model": "msgc", "data": "synthetic", "recall": {"R@1": 10.0}}
    old = [_job(tmp_path, f"{i}_x", {"results.json": row}) for i in range(2)]
    for j in old:
        (j / ".hydra" / "config.yaml").write_text("a: 1\n")
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    cb = CombineResults()
    cb.on_multirun_start(cfg)
    (old[1] / ".hydra" / "config.yaml").write_text("a: 2\n")  # job 1 of this run started, then failed
    _bump(old[1] / ".hydra" / "config.yaml", 10**9)
    _job(tmp_path, "2_x", {"results.json": row})
    cb.on_multirun_end(cfg)
    assert [r["job"] for r in json.loads((tmp_path / "combined.json").read_text())] == ["2_x"]
    err = capsys.readouterr().err
    assert f"1 job folder(s) in {tmp_path} are from an earlier multirun into the same folder, not this one's (0_x)" in err
    assert "multirun job 1_x: no results.json or metrics.json (failed or interrupted?); the results.json there " \
           "is an earlier multirun's; left out of combined.md" in err


def test_without_on_multirun_start_every_job_folder_counts(tmp_path):
    """Called on a finished sweep (no start recorded): every job folder is combined, as before."""
    row = {"model": "msgc", "data": "synthetic", "recall": {"R@1": 10.0}}
    for i in range(2):
        _job(tmp_path, f"{i}_x", {"results.json": row})
    CombineResults().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    assert len(json.loads((tmp_path / "combined.json").read_text())) == 2


def test_a_null_recall_is_a_dash_not_a_crash(tmp_path):
    """metrics.json / results.json write a NaN figure as null (strict JSON): the table shows '-'."""
    _job(tmp_path, "0_a", {"metrics.json": {"backbone": "msgc", "data": "synthetic",
                                            "metrics": {"test/R@1": None, "test/R@5": 70.0, "train/loss": None}}})
    _job(tmp_path, "1_b", {"results.json": {"model": "vgg16", "data": "pitts30k", "recall": {"R@1": 80.0, "R@5": None}}})
    CombineResults().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    table = (tmp_path / "combined.md").read_text().splitlines()
    assert table[2:] == ["| 0_a | msgc | synthetic | - | 70.0 |", "| 1_b | vgg16 | pitts30k | 80.0 | - |"]
