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


def _run_in_process(cwd: Path, monkeypatch, nb_path: Path = REPO / "notebooks" / "results.ipynb") -> dict:
    """Execute the notebook's code cells in this process (kernel cwd = ``cwd``); its namespace."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(cwd)
    shown: list = []
    ns = {"display": shown.append, "__name__": "__main__"}
    nb = nbformat.read(nb_path, as_version=4)
    for c in nb.cells:
        if c.cell_type == "code":
            exec(c.source, ns)
    ns["_shown"] = shown
    return ns


def _two_runs_of_one_backbone(root: Path) -> None:
    for run, r1 in (("a_run", 10.0), ("b_run", 30.0)):
        (root / run).mkdir(parents=True)
        (root / run / "metrics.json").write_text(json.dumps(
            {"backbone": "msgc", "data": "synthetic", "metrics": {"test/R@1": r1, "test/R@5": r1 + 20.0,
                                                                   "test/day/R@1": r1}}))


def test_missing_results_or_complexity_path_is_an_error(tmp_path, monkeypatch):
    """Before: a missing folder gave '0 runs', a missing PDR_VPR_COMPLEXITY 'no complexity JSON given'."""
    for var in ("PDR_VPR_COMPLEXITY", "PDR_VPR_LOCALIZE", "PDR_VPR_FIGURE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("PDR_VPR_RESULTS", str(tmp_path / "no_such_sweep"))
    with pytest.raises(FileNotFoundError, match="no_such_sweep"):
        _run_in_process(tmp_path, monkeypatch)
    _two_runs_of_one_backbone(tmp_path / "sweep")
    monkeypatch.setenv("PDR_VPR_RESULTS", str(tmp_path / "sweep"))
    monkeypatch.setenv("PDR_VPR_COMPLEXITY", str(tmp_path / "no_such_complexity.json"))
    with pytest.raises(FileNotFoundError, match="no_such_complexity.json"):
        _run_in_process(tmp_path, monkeypatch)
    monkeypatch.delenv("PDR_VPR_COMPLEXITY")
    monkeypatch.setenv("PDR_VPR_LOCALIZE", str(tmp_path / "no_such_localize"))
    with pytest.raises(FileNotFoundError, match="no_such_localize"):
        _run_in_process(tmp_path, monkeypatch)


@pytest.mark.parametrize("cwd", ["repo", "repo/notebooks"])
def test_default_results_folder_is_the_repositorys_logs(tmp_path, monkeypatch, cwd):
    """Before: the default Path('logs') resolved against the kernel's cwd (notebooks/ under Jupyter)."""
    for var in ("PDR_VPR_RESULTS", "PDR_VPR_COMPLEXITY", "PDR_VPR_LOCALIZE", "PDR_VPR_FIGURE"):
        monkeypatch.delenv(var, raising=False)
    repo = tmp_path / "repo"
    (repo / "notebooks").mkdir(parents=True)
    (repo / "src").mkdir()
    nb_path = repo / "notebooks" / "results.ipynb"
    nb_path.write_text((REPO / "notebooks" / "results.ipynb").read_text())
    with pytest.raises(FileNotFoundError, match=f"{repo / 'logs'}'"):  # no logs/ yet: named, not '0 runs'
        _run_in_process(tmp_path / cwd, monkeypatch, nb_path)
    _two_runs_of_one_backbone(repo / "logs")
    ns = _run_in_process(tmp_path / cwd, monkeypatch, nb_path)
    assert ns["RESULTS"].resolve() == (repo / "logs").resolve() and len(ns["runs"]) == 2


def test_two_runs_of_one_backbone_are_told_apart(tmp_path, monkeypatch):
    """Before: the tables' index was (data, model) and the legend 'model (data)': two msgc runs looked alike."""
    _two_runs_of_one_backbone(tmp_path / "sweep")
    monkeypatch.setenv("PDR_VPR_RESULTS", str(tmp_path / "sweep"))
    for var in ("PDR_VPR_COMPLEXITY", "PDR_VPR_LOCALIZE", "PDR_VPR_FIGURE"):
        monkeypatch.delenv(var, raising=False)
    ns = _run_in_process(tmp_path, monkeypatch)
    table = ns["recall_table"]
    assert list(table.index) == [("synthetic", "msgc", "a_run"), ("synthetic", "msgc", "b_run")]
    assert list(table["R@1"]) == [10.0, 30.0]
    cond = next(d for d in ns["_shown"] if hasattr(d, "index") and "condition" in (d.index.names or []))
    assert sorted(cond.index) == [("day", "msgc", "a_run"), ("day", "msgc", "b_run")]
    labels = ns["ax"].get_legend_handles_labels()[1]
    assert labels == ["msgc (synthetic, a_run)", "msgc (synthetic, b_run)"]
    import matplotlib.pyplot as plt
    plt.close("all")
