"""The results notebook executes on runs of the tiny city and draws the recall curves."""
from __future__ import annotations

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from src.train import train
from tests.conftest import REPO
from tests.training.test_train_e2e import _cfg


def test_results_notebook_executes(tmp_path, tiny_city, monkeypatch):
    sweep = tmp_path / "sweep"
    result = train(_cfg(sweep / "0_msgc", tiny_city, ["trainer.max_epochs=1", "trainer.limit_train_batches=2"]))
    assert "test/R@1" in result["metrics"]
    comp = tmp_path / "complexity.json"
    comp.write_text(json.dumps({"msgc": {"macs_224": 181.0, "params_paper": 1.11, "params_total": 1.2e6,
                                         "descriptor_dim": 24576}}))
    fig = tmp_path / "curves.png"
    monkeypatch.setenv("PDR_VPR_RESULTS", str(sweep))
    monkeypatch.setenv("PDR_VPR_COMPLEXITY", str(comp))
    monkeypatch.setenv("PDR_VPR_FIGURE", str(fig))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(REPO / "notebooks" / "results.ipynb", as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "\n".join(o.get("text", "") + json.dumps(o.get("data", {})) for c in nb.cells if c.cell_type == "code"
                        for o in c.get("outputs", []))
    assert "1 runs with Recall@N" in outputs
    assert "msgc" in outputs
    assert fig.is_file() and fig.stat().st_size > 1000


def test_load_runs_reads_src_trains_condition_figures(tmp_path):
    """src.train's metrics.json holds test/<condition>/R@N (no recall_by_condition): the condition table has them."""
    nb = nbformat.read(REPO / "notebooks" / "results.ipynb", as_version=4)
    src = next(c.source for c in nb.cells if c.cell_type == "code" and "def load_runs" in c.source)
    ns = {"Path": Path, "json": json}
    exec(src.split("runs = load_runs")[0], ns)
    (tmp_path / "0_msgc").mkdir()
    m = {f"test/R@{n}": 10.0 * n for n in (1, 5)}
    m.update({f"test/{c}/R@{n}": v + n for c, v in (("day", 50.0), ("night", 5.0)) for n in (1, 5)})
    (tmp_path / "0_msgc" / "metrics.json").write_text(json.dumps({"backbone": "msgc", "metrics": m}))
    (run,) = ns["load_runs"](tmp_path)
    assert run["recall"] == {"R@1": 10.0, "R@5": 50.0}
    assert run["by_condition"] == {"day": {"R@1": 51.0, "R@5": 55.0}, "night": {"R@1": 6.0, "R@5": 10.0}}
