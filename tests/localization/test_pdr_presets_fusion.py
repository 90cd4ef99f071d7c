"""The shipped pdr= presets through the default fusion (the two-track EKF bank, filter=imm) and the
pdr.use_mdr note of the localisation apps (they always run both PDR tracks)."""
from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.fusion.kalman import FusionConfig, default_config, fuse
from tests.conftest import compose_cfg
from tests.fusion._synth import make_pdr


def _preset(name, tmp_path) -> dict:
    """conf/pdr/<name>.yaml composed as src.localize does (PDRConfig fields)."""
    cfg = compose_cfg("localize", [f"pdr={name}"], tmp_path)
    d = OmegaConf.to_container(cfg.pdr, resolve=True)
    d.pop("_target_", None)
    return d


@pytest.fixture(scope="module")
def walk():
    from src.data.synthetic import SyntheticCity
    from src.localization.walk import WalkConfig, simulate_walk

    city = SyntheticCity.generate(seed=0, preset="tiny")
    return simulate_walk(city, WalkConfig(seed=1, length_m=160.0, park=False, lakeside=False))


def test_band_preset_runs_through_the_two_track_bank(walk, tmp_path):
    """pdr=band (Madgwick heading): the PDR and MDR-PDR tracks share their step times but their lengths differ by
    millimetres (the vertical acceleration depends on the attitude); the default fusion runs (was a ValueError
    'the alt PDR track must have the same steps (times and lengths)') and gives finite positions."""
    from src.localization.methods import run_methods

    rng = np.random.default_rng(0)
    cands = [b.xy[None] + rng.normal(0.0, 1.0, (5, 2)) for b in walk.beacons]
    out = run_methods(walk, cands, _preset("band", tmp_path), default_config(),
                      {"PDR-VPR (EKF)": {"base": "fusion"}})
    a, b = out["PDR"]["pdr"], out["MDR-PDR"]["pdr"]
    np.testing.assert_array_equal(a.step_t, b.step_t)
    assert np.abs(a.length - b.length).max() > 0           # the case the bank refused
    fr = out["PDR-VPR (EKF)"]["fusion"]
    assert fr is not None and fr.xy.shape == (len(b.length) + 1, 2) and np.all(np.isfinite(fr.xy))
    assert (fr.used_rank >= 0).any()                         # the fixes were used


def test_the_alt_filter_propagates_with_the_alt_tracks_lengths():
    """Same step times, other lengths: with the alt track the more probable model (imm_prior 0.3, no fixes) the
    bank reports the one-track EKF on the alt track, i.e. dead reckoning with the alt lengths."""
    rng = np.random.default_rng(1)
    n = 80
    head = np.cumsum(rng.normal(0.0, 0.05, n))
    L = rng.uniform(0.6, 0.8, n)
    base, alt = make_pdr(L, head, 0.003), make_pdr(L * 1.01, head + 0.02, 0.003)
    res = fuse(base, [], FusionConfig(filter="imm", imm_prior=0.3), alt=alt)
    one = fuse(alt, [], FusionConfig(filter="ekf"))
    np.testing.assert_allclose(res.xy, one.xy, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.xy, alt.xy, rtol=0, atol=1e-9)
    # the base model (first track) keeps its own lengths: reported with imm_prior 0.7
    res0 = fuse(base, [], FusionConfig(filter="imm", imm_prior=0.7), alt=alt)
    np.testing.assert_allclose(res0.xy, base.xy, rtol=0, atol=1e-9)
    # other step times are still refused
    late = make_pdr(L, head, 0.003, t0=0.1)
    with pytest.raises(ValueError, match="same steps"):
        fuse(base, [], FusionConfig(filter="imm"), alt=late)


def test_streaming_step_takes_the_alt_length():
    """MultiModelFusionFilter.step with alt (length, heading, heading_var) equals the batch run."""
    from src.fusion.imm import MultiModelFusionFilter

    rng = np.random.default_rng(2)
    n = 40
    head = np.cumsum(rng.normal(0.0, 0.05, n))
    L = rng.uniform(0.6, 0.8, n)
    base, alt = make_pdr(L, head, 0.003), make_pdr(L * 1.02, head, 0.003)
    fixes = {i: [base.xy[i + 1][None] + rng.normal(0.0, 1.0, (3, 2))] for i in range(5, n, 7)}
    cfg = FusionConfig(filter="imm", imm_output="mean")
    batch = MultiModelFusionFilter(cfg, base.xy[0]).run(
        [(base.length, base.heading, base.heading_var), (alt.length, alt.heading, alt.heading_var)], fixes)
    f = MultiModelFusionFilter(cfg, base.xy[0])
    xy = np.array([f.step(L[i], head[i], 0.003, fixes.get(i, []), alt=[(L[i] * 1.02, head[i], 0.003)]).xy
                   for i in range(n)])
    np.testing.assert_allclose(xy, batch["xy"], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="alt"):
        f.step(0.7, 0.0, 0.003, alt=[(0.0,)])


def test_use_mdr_false_is_noted_once_by_the_walks(capsys, tmp_path):
    """pdr=no_mdr in src.localize (simulated walks): both tracks run anyway (rows PDR and MDR-PDR); one note on
    stderr pointing to ext_base=PDR (was silently the default's table)."""
    from src.localization.methods import walk_pdr_settings

    need = {"heading_mode": "absolute"}
    walk_pdr_settings(_preset("default", tmp_path), need)
    assert capsys.readouterr().err == ""
    d = walk_pdr_settings(_preset("no_mdr", tmp_path), need)
    err = capsys.readouterr().err
    assert d["use_mdr"] is False
    assert err.count("\n") == 1 and "pdr.use_mdr=false" in err and "ext_base=PDR" in err


def test_use_mdr_false_is_noted_by_the_semireal_ablation(capsys, tmp_path, monkeypatch):
    """The semi-real ablation: one note for a folder of logs (not one per log), and one for a single log."""
    import src.localization.semireal as sr
    from src.utils.errors import DataError

    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("a.txt", "b.txt"):
        (logs / name).write_text("x")
    seen = []

    def one_log(f, out, *a, pdr_overrides=None, **k):   # stands in for the PDR + ablation of one log
        from src.localization.methods import note_both_tracks

        note_both_tracks(pdr_overrides)   # as run_recording does
        seen.append(dict(pdr_overrides))
        return {"name": f.stem, "sweep": {"0.7": {"methods": {m: {"p75_mean": 1.0} for m in
                                                              ("PDR", "MDR-PDR", sr.DEFAULT_METHOD)}}}}

    monkeypatch.setattr(sr, "run_recording", one_log)
    sr.run_folder(logs, None, FusionConfig(), sr.SimConfig(), seeds=1, ps=[0.7], oracle=False,
                  pdr_overrides={"use_mdr": False, "mdr_mode": "band"})
    err = capsys.readouterr().err
    assert err.count("pdr.use_mdr=false") == 1 and "ext_base=PDR" in err
    assert seen == [{"mdr_mode": "band"}] * 2   # run_pdr_pair sets use_mdr per track anyway
    monkeypatch.undo()

    import src.imu.loader as loader

    def no_log(*a, **k):
        raise DataError(None, "stop")

    monkeypatch.setattr(loader, "load_recording", no_log)
    with pytest.raises(DataError, match="stop"):
        sr.run_recording(logs / "a.txt", None, FusionConfig(), sr.SimConfig(), pdr_overrides={"use_mdr": False})
    assert capsys.readouterr().err.count("pdr.use_mdr=false") == 1
