"""The results notebook's localisation section reads the JSON of `python -m src.localize`."""
from __future__ import annotations

import json

import nbformat
from nbclient import NotebookClient

from tests.conftest import REPO, compose_cfg


def test_notebook_localization_section(tmp_path, tiny_city, monkeypatch):
    from src.localize import localize

    cfg = compose_cfg("localize", ["walk=short", "walks=1", "vpr=oracle", f"data.root={tiny_city}", "plots=false",
                                   "tensorboard=false"], tmp_path)
    localize(cfg)
    monkeypatch.setenv("PDR_VPR_RESULTS", str(tmp_path / "out"))
    monkeypatch.setenv("PDR_VPR_LOCALIZE", str(tmp_path / "out"))
    monkeypatch.setenv("PDR_VPR_FIGURE", str(tmp_path / "curves.png"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(REPO / "notebooks" / "results.ipynb", as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "\n".join(o.get("text", "") + json.dumps(o.get("data", {})) for c in nb.cells if c.cell_type == "code"
                        for o in c.get("outputs", []))
    assert "1 localisation runs" in outputs
    assert "PDR-VPR (GES)" in outputs and "oracle" in outputs
