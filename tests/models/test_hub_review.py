"""Review fixes of checkpoint reading, export and torch.hub:

* a checkpoint written before 7d4ddc6 (``functools.partial`` optimiser / scheduler factories in
  hyper_parameters) is read by checkpoint_info (src.evaluate / src.export) as by torch.hub, and torch's
  refusal text (ANSI escapes, a paragraph) never reaches an error;
* ``opset`` outside torch's range, and an exporter failure, are one line (no traceback, no IR dump);
* a download that is no checkpoint is not cached; a cached file that fails to load names how to re-download;
* ``map_location`` naming a device this machine lacks is one line (not "unreadable checkpoint"), and the
  returned model lives on ``map_location``;
* ``model_cfg.backbone: null`` is one line.
"""
from __future__ import annotations

import functools
import shutil
from pathlib import Path

import pytest
import torch

from src.models.place_model import load_place_model
from src.utils.errors import DataError
from src.utils.validate import checkpoint_info, torch_error_line
from tests.models.test_hubconf import TINY_MSGC, _hub_module, _write_ckpt

REPO = Path(__file__).resolve().parents[2]
URL = "https://example.org/run1/best.ckpt"


def _old_partial_ckpt(path: Path) -> torch.nn.Module:
    ref = _write_ckpt(path, TINY_MSGC)
    ck = torch.load(path, weights_only=True)
    ck["hyper_parameters"]["optimizer"] = functools.partial(torch.optim.Adam, lr=3e-5)
    ck["hyper_parameters"]["scheduler"] = functools.partial(torch.optim.lr_scheduler.StepLR, step_size=3)
    torch.save(ck, path)
    return ref


# ---------------------------------------------------------------- old checkpoints, torch's messages ----

def test_checkpoint_with_partial_factories_is_read_by_checkpoint_info(tmp_path):
    ref = _old_partial_ckpt(tmp_path / "old.ckpt")
    with pytest.raises(Exception):  # the premise: weights_only=True refuses it
        torch.load(tmp_path / "old.ckpt", weights_only=True)
    info = checkpoint_info(tmp_path / "old.ckpt")
    assert info["kind"] == "finetune" and info["backbone"] == "msgc"
    model = load_place_model(tmp_path / "old.ckpt", loaded=info["ckpt"])
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))


def test_export_takes_a_checkpoint_with_partial_factories(tmp_path):
    from tests.models.test_export import _export_cfg

    from src.models.export import run_export

    _old_partial_ckpt(tmp_path / "old.ckpt")
    info = run_export(_export_cfg(ckpt_path=str(tmp_path / "old.ckpt"), format="torchscript",
                                  output=str(tmp_path / "old.pt")))
    assert Path(info["path"]).is_file() and info["max_cosine_distance"] < 1e-4


def test_torch_refusal_text_is_shortened_and_has_no_ansi_escapes(tmp_path):
    _old_partial_ckpt(tmp_path / "old.ckpt")
    try:
        torch.load(tmp_path / "old.ckpt", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        line = torch_error_line(exc)
    assert "\x1b" not in line and "\n" not in line and len(line) <= 160
    assert "functools.partial" in line
    (tmp_path / "junk.ckpt").write_text("<html>503 try again later</html>")
    with pytest.raises(DataError, match=r"ckpt_path: not a readable checkpoint \(UnpicklingError: "
                                        r"invalid load key") as err:
        checkpoint_info(tmp_path / "junk.ckpt")
    assert "\x1b" not in str(err.value) and "\n" not in str(err.value)
    data = (tmp_path / "old.ckpt").read_bytes()
    (tmp_path / "cut.ckpt").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"cut.ckpt: ckpt_path: not a readable checkpoint \(\w+: ") as err:
        checkpoint_info(tmp_path / "cut.ckpt")
    assert len(str(err.value)) < 300 and "\x1b" not in str(err.value)


# ----------------------------------------------------------------------------------------- opset ----

class _ExpandAs(torch.nn.Module):
    """expand_as has no ONNX symbolic below opset 8."""

    def forward(self, x):
        y = x.mean((2, 3))
        return torch.nn.functional.normalize(y.expand_as(y), dim=1)


def test_opset_outside_torchs_range_is_one_line_before_any_work(tmp_path):
    from tests.models.test_export import _export_cfg

    from src.models.export import onnx_opset_range, run_export

    lo, hi = onnx_opset_range()
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    for bad in (hi + 1, lo - 1, 99):
        with pytest.raises(DataError, match=rf"opset={bad}: the ONNX exporter of torch .* supports opsets "
                                            rf"{lo} to {hi}"):
            run_export(_export_cfg(ckpt_path=str(tmp_path / "m.ckpt"), output=str(tmp_path / "m.onnx"), opset=bad))
    assert not (tmp_path / "m.onnx").exists()


def test_exporter_failure_is_one_line_and_no_ir_dump(tmp_path, capfd):
    from src.models.export import export_model

    (tmp_path / "old.onnx").write_bytes(b"previous")
    with pytest.raises(DataError, match=r"old.onnx: ONNX export with opset 7 failed \(OnnxExporterError: .*expand_as"
                                        r".*\); try another opset=") as err:
        export_model(_ExpandAs(), tmp_path / "old.onnx", "onnx", (32, 32), opset=7)
    assert "\n" not in str(err.value)
    out, errtext = capfd.readouterr()
    assert "Torch IR graph" not in out + errtext
    assert (tmp_path / "old.onnx").read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.onnx"]
    info = export_model(_ExpandAs(), tmp_path / "ok.onnx", "onnx", (32, 32), opset=17)  # a good opset still works
    assert info["max_cosine_distance"] < 1e-4


# ------------------------------------------------------------------------------------- hub cache ----

@pytest.fixture
def hub_dir(tmp_path):
    old = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))
    yield tmp_path / "hub" / "checkpoints" / "pdr_vpr"
    torch.hub.set_dir(old)


def test_a_bad_first_download_is_not_cached(tmp_path, monkeypatch, hub_dir):
    served = tmp_path / "served.ckpt"
    served.write_text("<html>503 try again later</html>")  # an error page served with status 200
    downloads = []

    def fake_download(url, dst, hash_prefix=None, progress=True):
        downloads.append(url)
        shutil.copyfile(served, dst)

    monkeypatch.setattr(torch.hub, "download_url_to_file", fake_download)
    hub = _hub_module()
    with pytest.raises(DataError, match=rf"{URL}: the downloaded file is not a readable checkpoint "
                                        r"\(UnpicklingError: .*\); it was not cached") as err:
        hub.msgc_netvlad(ckpt=URL)
    assert "\n" not in str(err.value)
    assert list(hub_dir.iterdir()) == []  # neither the junk nor a temporary
    ref = _write_ckpt(served, TINY_MSGC)  # the server is fixed: the next load downloads again
    model = hub.msgc_netvlad(ckpt=URL)
    assert downloads == [URL, URL]
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))
    assert len(list(hub_dir.iterdir())) == 1


def test_a_cached_file_that_fails_to_load_says_how_to_re_download(monkeypatch, hub_dir):
    hub = _hub_module()
    hub_dir.mkdir(parents=True)
    cached = hub_dir / hub._url_cache_name(URL)
    cached.write_text("<html>junk cached by an older version</html>")

    def no_download(*a, **k):  # pragma: no cover - the cached file is used
        raise AssertionError("downloaded although cached")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_download)
    with pytest.raises(DataError, match=rf"cannot be read as a torch checkpoint .*; it is the cached download of "
                                        rf"{URL}: delete {cached} to re-download it") as err:
        hub.msgc_netvlad(ckpt=URL)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------------------- map_location ----

@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_map_location_without_that_device_is_one_line(tmp_path):
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    for loc, word in (("cuda", "CUDA"), ("cuda:0", "CUDA"), (torch.device("cuda"), "CUDA")):
        with pytest.raises(DataError, match=rf"^map_location={loc}: no {word} device on this machine$"):
            torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "m.ckpt"),
                           map_location=loc)
    if not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        with pytest.raises(DataError, match=r"^map_location=mps: no MPS device on this machine$"):
            load_place_model(tmp_path / "m.ckpt", map_location="mps")
    with pytest.raises(DataError, match=r"map_location='gpu': not a device"):
        load_place_model(tmp_path / "m.ckpt", map_location="gpu")


def test_returned_model_lives_on_map_location(tmp_path):
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    model = load_place_model(tmp_path / "m.ckpt", map_location=torch.device("meta"))
    assert {p.device.type for p in model.parameters()} == {"meta"}
    model = torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "m.ckpt"),
                           map_location="meta")
    assert {p.device.type for p in model.parameters()} == {"meta"}
    model = load_place_model(tmp_path / "m.ckpt", map_location=lambda storage, loc: storage)  # torch.load's own
    assert {p.device.type for p in model.parameters()} == {"cpu"}
    if torch.cuda.is_available():  # pragma: no cover - GPU machines
        model = load_place_model(tmp_path / "m.ckpt", map_location="cuda")
        assert {p.device.type for p in model.parameters()} == {"cuda"}


# ------------------------------------------------------------------------------ backbone: null ----

def test_null_backbone_config_is_one_line(tmp_path):
    from tests.models.test_export import _export_cfg

    from src.models.export import run_export

    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    ck = torch.load(tmp_path / "m.ckpt", weights_only=True)
    ck["hyper_parameters"]["model_cfg"]["backbone"] = None
    torch.save(ck, tmp_path / "m.ckpt")
    want = r"m.ckpt: hyper_parameters\['model_cfg'\]\['backbone'\] is null"
    with pytest.raises(DataError, match=want):
        load_place_model(tmp_path / "m.ckpt")
    with pytest.raises(DataError, match=want):
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "m.ckpt"))
    with pytest.raises(DataError, match=want):
        run_export(_export_cfg(ckpt_path=str(tmp_path / "m.ckpt"), output=str(tmp_path / "m.onnx")))
    assert checkpoint_info(tmp_path / "m.ckpt")["backbone"] is None
