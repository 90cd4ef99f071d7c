"""Review 9: what a checkpoint may make this code run.

* ``model_cfg`` may build only this project's own backbone / aggregator classes; a nested ``_target_``
  (Hydra would call it with the file's arguments) or a foreign class is a one-line DataError, and nothing
  is called;
* a checkpoint, ``backbone.weights`` file or hub download is read with ``weights_only=True`` allowing only
  the types of this project's own checkpoints; any other pickled object is refused (one line naming the
  type) and its code does not run -- unless the user opts in with ``PDR_VPR_TRUST_CHECKPOINTS=1``;
* the project's own checkpoints (today's, and the optimiser-factory / omegaconf / numpy ones written before
  7d4ddc6) load without that variable.
"""
from __future__ import annotations

import functools
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from src.models.place_model import load_place_model
from src.utils.errors import DataError
from src.utils.validate import TRUST_ENV, CheckpointRefused, checkpoint_info, load_checkpoint
from tests.models.test_hubconf import AGG, TINY_MSGC, _hub_module, _write_ckpt

CALLS: list[str] = []
URL = "https://example.org/run9/best.ckpt"


def _record(what: str = "called") -> int:
    """Stands for any function a hostile file names (os.system, ...): records that it ran."""
    CALLS.append(what)
    return 4


class _Payload:
    def __reduce__(self):
        return (_record, ("pickle payload",))


@pytest.fixture(autouse=True)
def _clean(monkeypatch):
    monkeypatch.delenv(TRUST_ENV, raising=False)
    CALLS.clear()
    yield
    CALLS.clear()


def _with_model_cfg(path: Path, part: str, cfg: dict) -> None:
    ck = torch.load(path, weights_only=True)
    ck["hyper_parameters"]["model_cfg"][part] = cfg
    torch.save(ck, path)


def _with_payload(path: Path) -> None:
    ck = torch.load(path, weights_only=True)
    ck["hyper_parameters"]["x"] = _Payload()
    torch.save(ck, path)


# ------------------------------------------------------------------------ D1: _target_ in model_cfg ----

def test_a_nested_target_in_the_model_config_is_refused_and_not_called(tmp_path):
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    nested = {"_target_": f"{__name__}._record", "_args_": ["nested target"]}
    _with_model_cfg(tmp_path / "m.ckpt", "backbone", {**TINY_MSGC, "groups": nested})
    torch.load(tmp_path / "m.ckpt", weights_only=True)  # the premise: plain data only
    want = (r"m.ckpt: hyper_parameters\['model_cfg'\]\['backbone'\]\['groups'\] holds a nested _target_ "
            rf"\('{__name__}._record'\)")
    with pytest.raises(DataError, match=want) as err:
        load_place_model(tmp_path / "m.ckpt")
    assert "\n" not in str(err.value)
    with pytest.raises(DataError, match=want):
        _hub_module().msgc_netvlad(ckpt=str(tmp_path / "m.ckpt"))
    _with_model_cfg(tmp_path / "m.ckpt", "backbone", TINY_MSGC)  # deeper, in the aggregator, in a list
    _with_model_cfg(tmp_path / "m.ckpt", "aggregator", {**AGG, "alpha": [1.0, {"x": nested}]})
    with pytest.raises(DataError, match=r"\['aggregator'\]\['alpha'\]\[1\]\['x'\] holds a nested _target_"):
        load_place_model(tmp_path / "m.ckpt")
    assert CALLS == []


def test_only_this_projects_backbone_and_aggregator_classes_are_built(tmp_path, monkeypatch):
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    _with_model_cfg(tmp_path / "m.ckpt", "backbone", {**TINY_MSGC, "_target_": f"{__name__}._record"})
    monkeypatch.setenv(TRUST_ENV, "1")  # trusting the pickle does not widen the classes
    with pytest.raises(DataError, match=rf"m.ckpt: hyper_parameters\['model_cfg'\]\['backbone'\]\['_target_'\] = "
                                        rf"'{__name__}._record' is no backbone class of this project \(one of "
                                        r".*src.models.backbones.msgc.MSGCBackbone"):
        load_place_model(tmp_path / "m.ckpt")
    _with_model_cfg(tmp_path / "m.ckpt", "backbone", TINY_MSGC)
    _with_model_cfg(tmp_path / "m.ckpt", "aggregator", {**AGG, "_target_": "builtins.print"})
    with pytest.raises(DataError, match=r"\['aggregator'\]\['_target_'\] = 'builtins.print' is no aggregator "
                                        r"class of this project \(one of src.models.netvlad.NetVLAD\)"):
        load_place_model(tmp_path / "m.ckpt")
    _with_model_cfg(tmp_path / "m.ckpt", "aggregator", {**AGG, "_partial_": True})
    with pytest.raises(DataError, match=r"\['aggregator'\] has Hydra's _partial_ key"):
        load_place_model(tmp_path / "m.ckpt")
    assert CALLS == []


# ------------------------------------------------------------- D2: pickled objects, the opt-in ----

def test_a_pickled_object_is_refused_and_does_not_run_unless_the_user_opts_in(tmp_path, monkeypatch):
    ref = _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    _with_payload(tmp_path / "m.ckpt")
    want = (rf"m.ckpt: weights-only load refused: Unsupported global: GLOBAL {__name__}._record .*set "
            rf"{TRUST_ENV}=1 to load it")
    for load in (load_checkpoint, load_place_model, lambda p: _hub_module().msgc_netvlad(ckpt=str(p))):
        with pytest.raises(CheckpointRefused, match=want) as err:
            load(tmp_path / "m.ckpt")
        assert "\n" not in str(err.value)
    with pytest.raises(CheckpointRefused, match=r"m.ckpt: ckpt_path: weights-only load refused"):
        checkpoint_info(tmp_path / "m.ckpt")
    assert CALLS == []
    monkeypatch.setenv(TRUST_ENV, "1")  # a file the user trusts: loaded, and its pickle runs
    model = load_place_model(tmp_path / "m.ckpt")
    assert CALLS == ["pickle payload"]
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))


def test_backbone_weights_file_with_a_pickled_object_is_refused(tmp_path, monkeypatch):
    from hydra.utils import instantiate

    from src.models.backbones.base import load_weights

    bb = instantiate(TINY_MSGC)
    torch.save({"state_dict": bb.state_dict(), "meta": _Payload()}, tmp_path / "w.pth")
    with pytest.raises(CheckpointRefused, match=r"w.pth: weights-only load refused: Unsupported global"):
        load_weights(bb, tmp_path / "w.pth")
    assert CALLS == []
    monkeypatch.setenv(TRUST_ENV, "1")
    load_weights(bb, tmp_path / "w.pth")
    assert CALLS == ["pickle payload"]
    (tmp_path / "junk.pth").write_text("<html>503</html>")  # not a pickle: no retry, the plain error
    with pytest.raises(DataError, match=r"junk.pth: cannot be read as a torch checkpoint \(UnpicklingError: "
                                        r"invalid load key"):
        load_weights(bb, tmp_path / "junk.pth")


def test_a_download_with_a_pickled_object_is_refused_not_cached_and_run_once_when_trusted(tmp_path, monkeypatch):
    served = tmp_path / "served.ckpt"
    ref = _write_ckpt(served, TINY_MSGC)
    _with_payload(served)
    downloads = []

    def fake_download(url, dst, hash_prefix=None, progress=True):
        downloads.append(url)
        shutil.copyfile(served, dst)

    old = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))
    try:
        monkeypatch.setattr(torch.hub, "download_url_to_file", fake_download)
        hub = _hub_module()
        with pytest.raises(CheckpointRefused, match=rf"^{URL}: the download is not cached: weights-only load "
                                                    rf"refused: .*{TRUST_ENV}=1"):
            hub.msgc_netvlad(ckpt=URL)
        assert CALLS == [] and list((tmp_path / "hub" / "checkpoints" / "pdr_vpr").iterdir()) == []
        monkeypatch.setenv(TRUST_ENV, "1")
        model = hub.msgc_netvlad(ckpt=URL)
    finally:
        torch.hub.set_dir(old)
    assert downloads == [URL, URL]
    assert CALLS == ["pickle payload"]  # the download is read once, not again for the model
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))


# ---------------------------------------------------------------- our own checkpoints need no opt-in ----

def test_a_checkpoint_written_before_7d4ddc6_loads_without_the_opt_in(tmp_path):
    """Optimiser / scheduler factories (functools.partial), recall_ns as a ListConfig and the negative cache
    as an int64 numpy array, as `python -m src.train` wrote them before 7d4ddc6."""
    ref = _write_ckpt(tmp_path / "old.ckpt", TINY_MSGC)
    ck = torch.load(tmp_path / "old.ckpt", weights_only=True)
    ck["hyper_parameters"].update(
        optimizer=functools.partial(torch.optim.SGD, lr=1e-4, momentum=0.9),
        scheduler=functools.partial(torch.optim.lr_scheduler.StepLR, step_size=5),
        recall_ns=OmegaConf.create([1, 5, 10]), extra=OmegaConf.create({"a": {"b": [1, "x"]}}))
    ck["VPRDataModule"] = {"miner": {"neg_cache": np.arange(6, dtype=np.int64).reshape(3, 2)}}
    torch.save(ck, tmp_path / "old.ckpt")
    with pytest.raises(Exception):  # the premise: torch's own weights-only load refuses it
        torch.load(tmp_path / "old.ckpt", weights_only=True)
    got = load_checkpoint(tmp_path / "old.ckpt")
    assert list(got["hyper_parameters"]["recall_ns"]) == [1, 5, 10]
    assert got["VPRDataModule"]["miner"]["neg_cache"].tolist() == [[0, 1], [2, 3], [4, 5]]
    model = load_place_model(tmp_path / "old.ckpt")
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))


@pytest.mark.slow
def test_the_checkpoints_of_a_real_training_run_load_without_the_opt_in(tmp_path, tiny_city):
    from tests.training.test_train_e2e import COMMON, _cfg

    from src.models.backbones.base import load_init_checkpoint
    from src.train import train

    fine = train(_cfg(tmp_path / "ft", tiny_city, ["trainer.max_epochs=1", "trainer.limit_train_batches=2",
                                                   "test=false", "input_norm={}"]))
    ckpts = sorted(Path(fine["output_dir"], "checkpoints").glob("*.ckpt"))
    assert ckpts
    for ckpt in ckpts:
        assert checkpoint_info(ckpt)["kind"] == "finetune"
        model = load_place_model(ckpt)
        assert model.input_norm is not None
        hub = _hub_module().msgc_netvlad(ckpt=str(ckpt))
        x = torch.randn(1, 3, 48, 64)
        with torch.no_grad():
            torch.testing.assert_close(hub(x), model(x))
        load_init_checkpoint(model.backbone, ckpt)  # backbone.init_from= reads it too
    pre = train(_cfg(tmp_path / "pre", tiny_city, ["task=pretrain", "task.image_size=[32,32]", "trainer.max_epochs=1",
                                                   "task.datamodule.batch_size=16"], base=COMMON))
    pre_ckpts = sorted(Path(pre["output_dir"], "checkpoints").glob("*.ckpt"))
    assert pre_ckpts and all(checkpoint_info(c)["kind"] == "pretrain" for c in pre_ckpts)
    for ckpt in [*pre_ckpts, Path(pre["best_checkpoint"]).parent / "backbone.pt"]:
        load_init_checkpoint(model.backbone, ckpt)
