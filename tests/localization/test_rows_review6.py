"""Review 6 (rows): the semi-real PF row's fix std under fix_std= whichever fusion= is composed, and the walk
mode's RTS-smoothed row named and recorded as such."""
from __future__ import annotations

import copy
import json
import pickle

import pytest

from tests.conftest import compose_cfg
from tests.localization.test_semireal import _walk

PF = "PDR-VPR (PF)"


class _Captured(Exception):
    pass


def _cli_fusions(tmp_path, monkeypatch, extra):
    """``(fusion, ext_fusion)`` as ``python -m src.localize recording=...`` hands them to run_recording."""
    import src.localization.semireal as sr
    from src.localization.cli import semireal

    rec = tmp_path / "walk.txt"
    rec.write_text("x")
    seen = {}

    def capture(rec, out, fusion, sim, **kw):
        seen.update(fusion=fusion, ext_fusion=kw.get("ext_fusion"))
        raise _Captured

    monkeypatch.setattr(sr, "run_recording", capture)
    cfg = compose_cfg("localize", [f"recording={rec}", "seeds=1", "plots=false", *extra], tmp_path)
    with pytest.raises(_Captured):
        semireal(cfg)
    return seen["fusion"], seen["ext_fusion"]


def _row_stds(tmp_path, monkeypatch, extra):
    """{row: fusion.obs_std it ran with} of the semi-real ablation's extended rows under the CLI's fusions."""
    import src.localization.semireal as sr

    fusion, ext = _cli_fusions(tmp_path, monkeypatch, extra)
    used, orig = {}, sr.fuse
    truth, pdr, gt = _walk(n=120)

    def spy(pdr_, obs, cfg, **kw):
        used.setdefault(cfg.filter, set()).add(float(cfg.obs_std))
        return orig(pdr_, obs, cfg, **kw)

    monkeypatch.setattr(sr, "fuse", spy)
    sr.run_semireal({"PDR": truth, "MDR-PDR": pdr}, gt, sr.SimConfig(p=0.7), fusion, seeds=[0], compare_white=False,
                    ext_fusion=ext)
    return {"pf": used["pf"], "ekf": used["ekf"]}


@pytest.mark.parametrize("extra", [[], ["fusion=pf"], ["fusion=paper"]])
def test_pf_row_keeps_its_own_fix_std_under_auto_whichever_fusion(tmp_path, monkeypatch, extra):
    stds = _row_stds(tmp_path, monkeypatch, extra)
    assert stds["pf"] == {1.5}          # conf/fusion/pf.yaml's own, not the simulator's 1 m
    assert stds["ekf"] == {1.0}         # the other extended rows: fix_std=auto (sim.true_noise)


@pytest.mark.parametrize("extra", [[], ["fusion=pf"], ["fusion=paper"]])
def test_pf_row_takes_a_given_fix_std_whichever_fusion(tmp_path, monkeypatch, extra):
    stds = _row_stds(tmp_path, monkeypatch, [*extra, "fix_std=3"])
    assert stds["pf"] == {3.0} and stds["ekf"] == {3.0}


def test_pf_row_fix_std_null_and_auto_keep_the_composed_pf(tmp_path, monkeypatch):
    assert _row_stds(tmp_path, monkeypatch, ["fix_std=null"])["pf"] == {1.5}
    assert _row_stds(tmp_path, monkeypatch, ["fusion=pf", "fusion.obs_std=2.0", "fix_std=null"])["pf"] == {2.0}
    stds = _row_stds(tmp_path, monkeypatch, ["fusion=pf", "fusion.obs_std=2.0"])
    assert stds["pf"] == {2.0} and stds["ekf"] == {1.0}


def test_fix_std_survives_copies_and_json():
    from src.fusion.kalman import default_config
    from src.localization.fix_noise import FixStd, apply_fix_std, resolve_fix_std

    std, _ = resolve_fix_std(3, "semireal")
    f = apply_fix_std(default_config(), std)
    for o in (pickle.loads(pickle.dumps(f.obs_std)), copy.deepcopy(f.obs_std)):
        assert isinstance(o, FixStd) and o == 3.0 and o.given and o.composed == 2.5
    assert json.dumps({"s": f.obs_std}) == '{"s": 3.0}'
    auto, _ = resolve_fix_std("auto", "semireal")
    assert isinstance(auto, FixStd) and auto == 1.0 and not auto.given
    assert resolve_fix_std(None, "semireal")[0] is None


def test_walk_rts_row_named_offline():
    from src.fusion.kalman import FusionConfig
    from src.localization.ablation import fused_methods
    from src.localization.semireal import METHODS

    rts = fused_methods(FusionConfig(filter="ekf", smoother="rts"), None)
    assert "PDR-VPR (EKF + RTS, offline)" in rts and "PDR-VPR (EKF)" not in rts
    assert "PDR-VPR (EKF + RTS, offline)" in METHODS   # the semi-real row's own name
    assert "PDR-VPR (EKF)" in fused_methods(FusionConfig(filter="ekf"), None)
    # a row's own overrides name it as well
    own = fused_methods(FusionConfig(filter="imm"), {"PDR-VPR (EKF)": {"base": "fusion", "filter": "ekf",
                                                                       "smoother": "rts"}})
    assert list(own) == ["PDR-VPR (EKF + RTS, offline)"]


def test_walk_footer_and_json_record_the_smoother(tmp_path, tiny_city):
    from src.localize import localize

    base = ["walk=short", "walk.length_m=60", "walks=1", f"data.root={tiny_city}", "vpr=oracle", "plots=false",
            "tensorboard=false", "fusion.filter=ekf"]
    for smoother, label, footer in (("rts", "PDR-VPR (EKF + RTS, offline)", "fusion.smoother: rts"),
                                    ("none", "PDR-VPR (EKF)", None)):
        out = tmp_path / smoother
        localize(compose_cfg("localize", [*base, f"fusion.smoother={smoother}", f"output={out}"], tmp_path / "p"))
        saved = json.loads((out / "localize.json").read_text())
        assert saved["smoother"] == smoother and label in saved["methods"]
        md = (out / "localize.md").read_text()
        assert f"| {label} |" in md
        assert (footer in md) if footer else ("fusion.smoother" not in md)
