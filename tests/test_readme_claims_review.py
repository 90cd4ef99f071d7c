"""README claims a review found the code did not keep: the src.fusion alias, the particle filter's row
name, a fixed output= in a multirun, semi-real multiruns' combined table, ext_base, path-valued
overrides in job folder names, the eval.yaml comment and the missing-checkpoint hint."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from omegaconf import OmegaConf, open_dict

import src.localization.semireal  # noqa: F401 - imported by every localize mode (filterpy, scipy: ~3 s once)
from src.utils.errors import DataError
from tests.conftest import CONF, REPO, compose_cfg


@pytest.fixture
def hydra_cfg_restored(monkeypatch):
    """HydraConfig's config as it was before the test (the tests below set it for their mode)."""
    from hydra.core.hydra_config import HydraConfig

    monkeypatch.setattr(HydraConfig.instance(), "cfg", HydraConfig.instance().cfg)


def _compose(app: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(app, overrides=overrides, return_hydra_config=True)


def _multirun_cfg(app: str, overrides: list[str], job_dir):
    """``app``'s config as one job of a multirun sees it (HydraConfig set, its job folder ``job_dir``)."""
    from hydra.core.hydra_config import HydraConfig

    cfg = _compose(app, ["hydra.mode=MULTIRUN", *overrides])
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(job_dir)
        if "paths" in cfg:
            cfg.paths.output_dir = str(job_dir)
    HydraConfig().set_config(cfg)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg


# ---------------------------------------------------------------- 1. src.fusion = src.localize ----

def test_fusion_alias_dispatches_the_modes_as_src_localize(tmp_path, monkeypatch, capsys, hydra_cfg_restored):
    """``python -m src.fusion recording=R candidates=measured`` ran the simulated-candidates ablation."""
    import sys

    from src.fusion.__main__ import main

    rec = tmp_path / "walk.txt"
    rec.write_text("x\n")
    seen = []
    fake = SimpleNamespace(run_measured=lambda cfg: seen.append(cfg) or {"methods": {"PDR-VPR (EKF)": {"p75_mean": 3.5},
                                                                                 "PDR-VPR (GES)": {"p75_mean": 4.0}}})
    monkeypatch.setitem(sys.modules, "src.localization.measured", fake)   # what src.localize dispatches to
    cfg = compose_cfg("localize", [f"recording={rec}", "candidates=measured", "ckpt_path=/x.ckpt"], tmp_path)
    assert main(cfg) == 3.5 and len(seen) == 1
    for over, msg in (({"candidates": "bogus"}, "candidates must be simulated or measured, got 'bogus'"),
                      ({"candidates": "simulated", "photos": str(tmp_path)},
                       "a real walk needs recording=, photos= and database= together"),
                      ({"recording": None, "photos": None}, "recording is required: python -m src.fusion recording=PATH")):
        for k, v in over.items():
            cfg[k] = v
        with pytest.raises(SystemExit) as e:
            main(cfg)
        assert e.value.code == 2 and msg in capsys.readouterr().err


# ------------------------------------------------------------------- 2. the composed filter's row ----

@pytest.mark.parametrize("filt, row", [("imm", "PDR-VPR (EKF)"), ("ekf", "PDR-VPR (EKF)"), ("pf", "PDR-VPR (PF)")])
def test_the_composed_filters_row_is_named_after_it(filt, row):
    from src.localization.ablation import fused_methods

    names = list(fused_methods(SimpleNamespace(filter=filt), None))
    assert names == ["PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", row]
    spec = {"PDR-VPR (GES)": {"base": "paper", "mode": "ges"}, "PDR-VPR (EKF)": {"base": "fusion", "filter": "pf"}}
    assert list(fused_methods(SimpleNamespace(filter="imm"), spec))[-1] == "PDR-VPR (PF)"   # the row's own filter
    taken = {"PDR-VPR (PF)": {"base": "paper"}, "PDR-VPR (EKF)": {"base": "fusion"}}
    assert list(fused_methods(SimpleNamespace(filter="pf"), taken)) == list(taken)        # a name in use: kept


def test_walk_ablation_runs_the_pf_row_under_its_name_and_records_the_filter(monkeypatch):
    import src.localization.ablation as ab
    from src.localization.walk import WalkConfig

    seen = {}
    walk = SimpleNamespace(distance=10.0, t=np.array([0.0, 5.0]), step_t=np.array([1.0]),
                           recording=SimpleNamespace(n=2), beacons=[])

    def methods(walk, cands, pdr, fusion, fused):
        seen["fused"] = list(fused)
        return {n: {"pdr": None, "fusion": None} for n in ("MDR-PDR", *fused)}

    stats = {"steps": {"p50": 1.0, "p75": 2.0, "p95": 3.0}, "checkpoints": {"p50": 1.0, "p75": 2.0, "p95": 3.0}}
    monkeypatch.setattr(ab, "simulate_walk", lambda *a, **k: walk)
    monkeypatch.setattr(ab, "run_methods", methods)
    monkeypatch.setattr(ab, "error_stats", lambda w, tr: {**json.loads(json.dumps(stats)), "errors_steps": np.ones(1),
                                                          "errors_checkpoints": np.ones(1)})
    monkeypatch.setattr(ab, "beacon_recall", lambda b, c: {"recall_covered": 1.0, "recall_all": 1.0})
    monkeypatch.setattr(ab, "ges_outcomes", lambda *a: {})
    rep = ab.run_ablation(None, lambda b, i: [], WalkConfig(), [0], {},
                          SimpleNamespace(filter="pf"), keep_first=False)
    assert seen["fused"][-1] == "PDR-VPR (PF)" and "PDR-VPR (EKF)" not in rep["methods"]
    assert rep["filter"] == "pf" and "fusion.filter: pf" in ab.markdown_table(rep)


# --------------------------------------------------------------- 3. a fixed output= in a multirun ----

@pytest.mark.parametrize("app, module, runner, key", [
    ("complexity", "src.complexity", "run_complexity", "output"), ("bench", "src.bench", "run_speed", "output"),
    ("export", "src.export", "run_export", "output"), ("crossval", "src.pdr.crossval.__main__", None, "out")])
def test_a_fixed_output_in_a_multirun_is_refused_before_any_work(app, module, runner, key, tmp_path, monkeypatch,
                                                                  capsys, hydra_cfg_restored):
    """``src.complexity -m only=[msgc],[alexnet] output=X`` kept only the last job's JSON."""
    import importlib

    mod = importlib.import_module(module)
    if runner:
        monkeypatch.setattr(mod, runner, lambda cfg: pytest.fail("ran despite the fixed output"))
    else:
        import src.pdr.crossval.report as report

        monkeypatch.setattr(report, "single_level", lambda cfg: pytest.fail("ran despite the fixed out"))
    extra = ["ckpt_path=/x.ckpt"] if app == "export" else []
    cfg = _multirun_cfg(app, [f"{key}={tmp_path / 'x.json'}", *extra], tmp_path / "sweep" / "0")
    with pytest.raises(SystemExit) as e:
        mod.main(cfg)
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"error: {key}={tmp_path / 'x.json'}: in a multirun (-m) every job would write" in err
    assert "combined.md" not in err and "\n" not in err.strip()
    # inside the job's own folder: distinct per job, allowed
    from src.utils.validate import check_sweep_output

    cfg[key] = str(tmp_path / "sweep" / "0" / "x.json")
    check_sweep_output(cfg, key=key)


def test_the_multirun_message_promises_combined_md_only_where_the_app_writes_one(tmp_path, hydra_cfg_restored):
    from src.utils.validate import check_sweep_output

    pdr = _multirun_cfg("pdr", ["recording=x", f"output={tmp_path / 'o.json'}"], tmp_path / "j")
    with pytest.raises(DataError, match="each job writes into its own folder$"):
        check_sweep_output(pdr)
    loc = _multirun_cfg("localize", [f"output={tmp_path / 'o'}"], tmp_path / "j")
    with pytest.raises(DataError, match="each job writes into its own folder, and the sweep folder gets combined.md$"):
        check_sweep_output(loc)


# ------------------------------------------------------------------ 4. semi-real multiruns combine ----

def _job(root, rel, config: dict, name: str | None = None, report: dict | None = None):
    d = root / rel
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(config)))
    if name:
        (d / name).write_text(json.dumps(report))
    return d


def _m(mean, std=None):
    return {"p75_mean": mean, **({} if std is None else {"p75_std": std})}


def test_semireal_measured_and_photo_jobs_are_combined_not_called_failed(tmp_path, capsys):
    from src.localization.multirun import CombineLocalize

    rec = tmp_path / "walk01.txt"
    rec.write_text("x\n")
    one = {"recording": str(rec), "name": "walk01",
           "main": {"p": 0.7, "methods": {"PDR": _m(8.0, 0.1), "MDR-PDR": _m(9.0, 0.2), "PDR-VPR (GES)": _m(6.0, 0.3),
                                          "PDR-VPR (EKF)": _m(5.0, 0.4), "PDR-VPR (PF)": _m(5.5, 0.5)}}}
    folder = {"folder": str(tmp_path), "logs": {"a": {}, "b": {}}, "sim": {"p": 0.7},
              "mean": {"0.7": {"PDR": 7.0, "MDR-PDR": 8.0, "PDR-VPR (GES)": 6.0}, "1": {"PDR": 0.0}}}
    meas = {"recording": str(rec), "model": "/c/msgc.ckpt", "recall_at_1_25m": 0.5, "logs": {"walk01": {}},
            "methods": {"MDR-PDR": _m(9.0), "PDR-VPR (GES)": _m(4.5)}}
    photo = {"recording": str(rec), "photos": "p", "database": "d", "photos_detail": [1], "trajectories": {"x": 1},
             "methods": {"MDR-PDR": {"p75_m": 7.0}, "PDR-VPR (GES)": {"p75_m": 3.0}}}
    _job(tmp_path, "0_seeds=1", {"recording": str(rec)}, "ablation.json", one)
    _job(tmp_path, "1_seeds=2", {"recording": str(tmp_path)}, "ablation_all.json", folder)
    _job(tmp_path, "2_seeds=3", {"recording": str(rec), "candidates": "measured"}, "measured.json", meas)
    _job(tmp_path, "3_seeds=4", {"recording": str(rec), "photos": "p", "database": "d"}, "recorded.json", photo)
    _job(tmp_path, "4_seeds=5", {"recording": str(rec)})                          # failed: wrote nothing
    CombineLocalize().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    err = capsys.readouterr().err
    assert "no localize.json" not in err
    assert "multirun job 4_seeds=5: no ablation.json (failed or interrupted?); left out of combined.md" in err
    lines = (tmp_path / "combined.md").read_text().splitlines()
    assert lines[0] == ("| job | VPR | condition / recording | beacon R@1 (covered) | PDR p75 (m) | MDR-PDR p75 (m) | "
                        "PDR-VPR (GES) p75 (m) | PDR-VPR (EKF) p75 (m) | PDR-VPR (PF) p75 (m) | GES vs MDR-PDR p75 |")
    assert lines[2:] == [
        "| 0_seeds=1 | simulated (p = 0.7) | walk01 | - | 8.00 ± 0.10 | 9.00 ± 0.20 | 6.00 ± 0.30 | 5.00 ± 0.40 | "
        "5.50 ± 0.50 | +33.3 % |",
        f"| 1_seeds=2 | simulated (p = 0.7) | {tmp_path.name} (2 logs) | - | 7.00 | 8.00 | 6.00 | - | - | +25.0 % |",
        "| 2_seeds=3 | measured (msgc.ckpt) | walk01.txt | - | - | 9.00 | 4.50 | - | - | +50.0 % |",
        "| 3_seeds=4 | photos | walk01.txt | - | - | 7.00 | 3.00 | - | - | +57.1 % |"]
    rows = json.loads((tmp_path / "combined.json").read_text())
    assert [r["job"] for r in rows] == ["0_seeds=1", "1_seeds=2", "2_seeds=3", "3_seeds=4"]
    assert "trajectories" not in rows[3]


def test_walk_jobs_still_combine_as_before(tmp_path):
    from src.localization.multirun import combined_table

    row = {"job": "0_x", "vpr": "oracle", "condition": "day", "beacon_recall_covered": 0.5,
           "methods": {"PDR": {"steps_p75_mean": 9.0, "steps_p75_std": 1.0},
                       "MDR-PDR": {"steps_p75_mean": 4.0, "steps_p75_std": 0.5},
                       "PDR-VPR (PF)": {"steps_p75_mean": 2.0, "steps_p75_std": 0.1}}}
    lines = combined_table([row]).splitlines()
    assert lines[0].startswith("| job | VPR | condition | beacon R@1 (covered) | MDR-PDR p75 (m) | PDR-VPR (PF) p75")
    assert lines[2] == "| 0_x | oracle | day | 50.0 % | 4.00 ± 0.50 | 2.00 ± 0.10 | - |"


# ------------------------------------------------------------------------------------ 5. ext_base ----

def test_ext_base_is_a_localize_setting(tmp_path):
    assert OmegaConf.load(CONF / "localize.yaml").ext_base == "MDR-PDR"   # what the code reads by default
    assert compose_cfg("localize", ["recording=x", "ext_base=PDR"], tmp_path).ext_base == "PDR"


# ------------------------------------------------------------- 6. path-valued overrides, job names ----

@pytest.mark.parametrize("app, overrides", [
    ("pdr", ["recording=/abs/walk.txt", "output=/abs/o.json"]),
    ("localize", ["recording=/abs/walk.txt", "photos=/abs/p", "database=/abs/d", "recorded.truth=/abs/t.csv",
                  "measured_retrievals=/abs/m.npz", "recorded.photo_times=/abs/t.csv", "vpr.ckpt_path=/abs/c.ckpt"]),
    ("retrieve", ["database=/abs/d", "queries=/abs/q", "database_csv=/abs/d.csv", "cache_dir=/abs/c"]),
    ("crossval", ["folder=/abs/logs", "out=/abs/cv.json"])])
def test_path_valued_overrides_stay_out_of_job_folder_names(app, overrides):
    name = _compose(app, ["seeds=2" if app == "localize" else "plot=false" if app == "pdr" else
                          "k=5" if app == "retrieve" else "limit=1", *overrides]).hydra.job.override_dirname
    assert "/" not in name and "=" in name and "," not in name


# ------------------------------------------------------------------- 8. / 9. comment and hint ----

def test_eval_yaml_multirun_comment_gives_a_runnable_sweep():
    line = next(ln for ln in (CONF / "eval.yaml").read_text().splitlines() if "combine_results:" in ln)
    assert "-m ckpt_path=A,B" in line and "backbone=" not in line


def test_a_missing_checkpoint_gets_a_checkpoint_hint(tmp_path, capsys):
    from omegaconf.errors import MissingMandatoryValue

    from src.utils.runtime import cli_errors, example_value, require_values

    with pytest.raises(DataError, match=r"e\.g\. ckpt_path=/path/to/checkpoint\.ckpt$"):
        require_values(OmegaConf.create({"ckpt_path": "???"}))
    with pytest.raises(DataError, match=r"e\.g\. data\.root=/path/to/dataset"):
        require_values(OmegaConf.create({"data": {"root": "???"}}))

    @cli_errors
    def app():
        raise MissingMandatoryValue("ckpt_path")

    with pytest.raises(SystemExit):
        app()
    assert "e.g. ckpt_path=/path/to/checkpoint.ckpt" in capsys.readouterr().err
    assert example_value("recording") == "/path/to/recording.txt" and example_value("queries") == "/path/to/queries"
    assert REPO.is_dir()
