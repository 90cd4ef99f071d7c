"""CombineLocalize: a localize multirun's jobs -> one combined table; a job without a usable
localize.json is named in a warning, and a rerun into the same sweep folder combines only its own jobs."""
import json

from omegaconf import OmegaConf

from src.localization.multirun import CombineLocalize

ROW = {"vpr": "msgc", "condition": "day", "beacon_recall_covered": 0.5,
       "methods": {"MDR-PDR": {"steps_p75_mean": 4.0, "steps_p75_std": 0.5}}}


def _job(root, rel, text=None):
    d = root / rel
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "config.yaml").write_text("a: 1\n")
    if text is not None:
        (d / "localize.json").write_text(text)
    return d


def _cfg(sweep):
    return OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}})


def test_a_job_without_a_usable_localize_json_is_named_in_a_warning(tmp_path, capsys):
    _job(tmp_path, "0_walk.condition=day")                              # failed: none written
    _job(tmp_path, "1_walk.condition=sunset", '{"methods": {')          # truncated
    _job(tmp_path, "2_walk.condition=night", "[1, 2]")                  # not an object
    _job(tmp_path, "3_walk.condition=dusk", json.dumps(ROW))
    CombineLocalize().on_multirun_end(_cfg(tmp_path))
    rows = json.loads((tmp_path / "combined.json").read_text())
    assert [r["job"] for r in rows] == ["3_walk.condition=dusk"]
    assert "| 3_walk.condition=dusk | msgc | day | 50.0 % | 4.00 ± 0.50 |" in (tmp_path / "combined.md").read_text()
    err = capsys.readouterr().err
    assert "multirun job 0_walk.condition=day: no localize.json (failed or interrupted?); left out of combined.md" in err
    assert "multirun job 1_walk.condition=sunset: localize.json is not valid JSON; left out of combined.md" in err
    assert "multirun job 2_walk.condition=night: localize.json is not a JSON object; left out of combined.md" in err


def test_a_rerun_into_the_same_sweep_dir_leaves_the_earlier_jobs_out(tmp_path, capsys):
    _job(tmp_path, "0_walk.condition=day", json.dumps(ROW))
    _job(tmp_path, "1_walk.condition=night", json.dumps({**ROW, "condition": "night"}))
    cb = CombineLocalize()
    cb.on_multirun_start(_cfg(tmp_path))
    _job(tmp_path, "0_walk.condition=dusk", json.dumps({**ROW, "condition": "dusk"}))  # this run's only job
    cb.on_multirun_end(_cfg(tmp_path))
    rows = json.loads((tmp_path / "combined.json").read_text())
    assert [r["condition"] for r in rows] == ["dusk"]
    cap = capsys.readouterr()
    assert "Combined localisation results of 1 jobs" in cap.out
    assert ("2 job folder(s) in " + str(tmp_path) + " are from an earlier multirun into the same folder, not this "
            "one's (0_walk.condition=day, 1_walk.condition=night); left out of combined.md") in cap.err


def test_null_figures_are_dashes_not_a_crash(tmp_path):
    """localize.json writes a NaN as null (strict JSON): no covered beacon, no GES row, a null p75."""
    from src.localization.multirun import combined_table

    row = {**ROW, "beacon_recall_covered": None, "p75_improvement_ges_over_mdr_pct": {"mean": None, "std": None},
           "methods": {"MDR-PDR": {"steps_p75_mean": 4.0, "steps_p75_std": None},
                       "PDR-VPR (GES)": {"steps_p75_mean": None, "steps_p75_std": None}}, "job": "0_x"}
    line = combined_table([row, {**ROW, "job": "1_y"}]).splitlines()
    assert line[2] == "| 0_x | msgc | day | - | 4.00 ± - | - | - |"
    assert line[3] == "| 1_y | msgc | day | 50.0 % | 4.00 ± 0.50 | - | - |"
