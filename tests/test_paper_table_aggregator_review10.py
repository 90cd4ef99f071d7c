"""Review round 10 (extension), B3: benchmarks/paper_table.py named every row by its backbone only, so an
MSGC+GeM model was "MSGC-NetVLAD" with the paper's place "2 (close to VGG16)", two tinycnn rows (GeM and
NetVLAD) were both "tinycnn", and paper_table.json recorded no aggregator. Rows are named by backbone and
aggregator, the JSON rows carry the aggregator, and only the paper's backbones with NetVLAD get its place;
the paper's five NetVLAD models keep their names (tests/test_paper_table*.py pin them)."""
from __future__ import annotations

import json

import torch.nn as nn


def _row(b: str, agg: str | None, r1: float, r5: float = 50.0, macs: float = 100.0) -> dict:
    r = {"job": f"{b}_{agg}", "backbone": b, "params_M": 1.0, "macs_224_M": macs,
         "synthetic_test": {"recall": {"R@1": r1, "R@5": r5, "R@10": r5, "R@20": r5, "R@25": r5}}}
    if agg is not None:
        r["aggregator"] = agg
    return r


def _rows():
    return [_row("tinycnn", "GeM", 41.7), _row("tinycnn", "NetVLAD", 8.3, 40.0), _row("msgc", "GeM", 8.3, 83.3),
            _row("msgc", "NetVLAD", 16.7)]


def test_rows_are_named_by_backbone_and_aggregator():
    from benchmarks.paper_table import label, ranking

    assert [label(r) for r in _rows()] == ["tinycnn-GeM", "tinycnn-NetVLAD", "MSGC-GeM", "MSGC-NetVLAD"]
    assert ranking(_rows()) == "tinycnn-GeM > MSGC-NetVLAD > MSGC-GeM = tinycnn-NetVLAD"
    # the paper's five with NetVLAD, and rows of a JSON without an aggregator field, keep their names
    for b, name in (("vgg16", "VGG16-NetVLAD"), ("alexnet", "AlexNet-NetVLAD"), ("mobilenetv3", "MobileNetV3-NetVLAD"),
                    ("ghostnet", "GhostNet-NetVLAD"), ("msgc", "MSGC-NetVLAD")):
        assert label(_row(b, "NetVLAD", 1.0)) == label(_row(b, None, 1.0)) == name
    assert label(_row("tinycnn", None, 1.0)) == "tinycnn"


def test_only_the_papers_configurations_get_its_place():
    from pathlib import Path

    from benchmarks.paper_table import header, markdown

    cells = {line.split(" | ")[0][2:]: (line.split(" | ")[12], line.split(" | ")[13])
             for line in markdown(_rows()).splitlines()[2:]}
    assert cells == {"tinycnn-GeM": ("1", "-"), "MSGC-NetVLAD": ("2", "2 (close to VGG16)"),
                     "MSGC-GeM": ("3", "-"), "tinycnn-NetVLAD": ("4", "-")}
    head = header(_rows(), Path("sweep"), 1)
    assert "No paper's place for MSGC-GeM: the paper ranks its backbones with NetVLAD only." in head
    paper_only = [_row("msgc", "NetVLAD", 16.7), _row("alexnet", "NetVLAD", 10.0)]
    assert "No paper's place" not in header(paper_only, Path("sweep"), 1)
    assert markdown(paper_only) == markdown([{k: v for k, v in r.items() if k != "aggregator"} for r in paper_only])


def test_the_figure_names_points_by_model(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.paper_table import figure

    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    rows = [_row("msgc", "GeM", 8.3, macs=179.0), _row("msgc", "NetVLAD", 16.7, macs=180.0)]
    figure(rows, tmp_path / "f.png")
    assert [t.get_text() for t in figs[-1].axes[0].texts] == ["MSGC-GeM", "MSGC"]


class GeM(nn.Module):
    """A stand-in for a researcher's aggregator (its class name is what the table shows)."""


def test_the_json_rows_record_the_checkpoints_aggregator(tmp_path, monkeypatch):
    import benchmarks.paper_table as pt
    import src.models.complexity as cx
    import src.models.place_model as pm

    sweep = tmp_path / "sweep"
    figures = {f"test/R@{n}": v for n, v in zip((1, 5, 10, 20, 25), (8.3, 83.3, 100.0, 100.0, 100.0))}
    for i, (agg, r1) in enumerate((("gem", 8.3), ("netvlad", 16.7))):
        job = sweep / f"{i}_aggregator={agg}"
        (job / ".hydra").mkdir(parents=True)
        (job / ".hydra" / "config.yaml").write_text(
            "task: {image_size: [48, 64], datamodule: {batch_size: 4, mining: {num_negs: 10}}}\n"
            "trainer: {max_epochs: 1}\nbackbone: {_target_: src.models.backbones.msgc.MSGCBackbone}\n")
        (job / "best.ckpt").write_bytes(b"")
        (job / "metrics.json").write_text(json.dumps({
            "backbone": "msgc", "best_checkpoint": str(job / "best.ckpt"), "output_dir": str(job),
            "data_root": str(tmp_path), "global_step": 3, "metrics": {**figures, "test/R@1": r1}}))
    from src.models.netvlad import NetVLAD

    models = {"gem": GeM(), "netvlad": NetVLAD(num_clusters=2, dim=4)}

    def load(path, *a, **k):
        m = nn.Module()
        m.aggregator = models["gem" if "=gem" in str(path) else "netvlad"]
        return m

    monkeypatch.setattr(pm, "load_place_model", load)
    monkeypatch.setattr(cx, "model_complexity", lambda model, name=None, *a, **k: {"macs_224": 1.0,
                                                                                  "params_paper": 1.0})
    monkeypatch.setattr(pt, "synthetic_test_source", lambda cfg: None)
    monkeypatch.setattr(pt, "chance_recall", lambda src: {f"R@{n}": 0.0 for n in pt.NS})
    pt.main([str(sweep), "--no-speed", "--output", str(tmp_path / "out")])
    rows = json.loads((tmp_path / "out" / "paper_table.json").read_text())["rows"]
    assert [(r["backbone"], r["aggregator"]) for r in rows] == [("msgc", "GeM"), ("msgc", "NetVLAD")]
    md = (tmp_path / "out" / "paper_table.md").read_text()
    assert "| MSGC-GeM | 8.3 |" in md and "| MSGC-NetVLAD | 16.7 |" in md
    assert "MSGC-NetVLAD > MSGC-GeM" in md
