"""Review round 10 (plots): a job whose R@1 is NaN (metrics.json null) in benchmarks/paper_table.py.

Before: NaN compared as nothing, so that job sorted first, took place "1" (and the last real job slid up),
headed the "Ranking here" sentence, and was silently absent from both panels of recall_vs_cost.png.
"""
from __future__ import annotations

import math

import pytest


def _row(b: str, macs: float, r1: float, r5: float) -> dict:
    return {"job": b, "backbone": b, "params_M": 1.0, "macs_224_M": macs,
            "synthetic_test": {"recall": {"R@1": r1, "R@5": r5, "R@10": r5, "R@20": r5, "R@25": r5}}}


NAN = float("nan")


def _rows():
    return [_row("msgc", 300.0, 40.0, 60.0), _row("vgg16", 15000.0, NAN, NAN), _row("alexnet", 700.0, 30.0, 50.0)]


def test_a_nan_job_is_ranked_last_without_a_place():
    from benchmarks.paper_table import _ranked, markdown, places

    for rows in (_rows(), _rows()[::-1]):
        assert [(r["backbone"], p) for r, p in zip(_ranked(rows), places(rows))] == [
            ("msgc", "1"), ("alexnet", "2"), ("vgg16", "-")]
    assert markdown(_rows()) == markdown(_rows()[::-1])
    got = {line.split(" | ")[0][2:]: line.split(" | ")[12] for line in markdown(_rows()).splitlines()[2:]}
    assert got == {"MSGC-NetVLAD": "1", "AlexNet-NetVLAD": "2", "VGG16-NetVLAD": "-"}


def test_a_nan_r5_sorts_after_a_present_one_at_the_same_r1():
    from benchmarks.paper_table import _ranked, places

    rows = [_row("msgc", 300.0, 40.0, NAN), _row("alexnet", 700.0, 40.0, 50.0), _row("ghostnet", 50.0, 40.0, NAN)]
    assert [r["backbone"] for r in _ranked(rows)] == ["alexnet", "ghostnet", "msgc"]
    assert places(rows) == ["1", "2=", "2="]


def test_the_ranking_sentence_names_the_nan_job_as_not_ranked():
    from benchmarks.paper_table import ranking

    assert ranking(_rows()) == "MSGC-NetVLAD > AlexNet-NetVLAD; not ranked (no R@1 figure): VGG16-NetVLAD"
    assert ranking([_row("vgg16", 1.0, NAN, NAN)]) == "none; not ranked (no R@1 figure): VGG16-NetVLAD"
    assert ranking(_rows()[:1] + _rows()[2:]) == "MSGC-NetVLAD > AlexNet-NetVLAD"


def test_the_figure_names_the_jobs_it_could_not_draw(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.paper_table import figure

    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    figure(_rows(), tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    for ax, n in zip(figs[-1].axes, (1, 5)):
        points = [tuple(map(float, c.get_offsets()[0])) for c in ax.collections]
        assert sorted(points) == [(300.0, {1: 40.0, 5: 60.0}[n]), (700.0, {1: 30.0, 5: 50.0}[n])]
        assert all(math.isfinite(t.xy[1]) for t in ax.texts)
        assert [t.get_text() for t in ax.texts] == ["MSGC", "AlexNet"]
        assert ax.get_title() == f"not drawn (no R@{n} / MACs figure): VGG16-NetVLAD"


def test_a_figure_of_complete_jobs_has_no_note(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.paper_table import figure

    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    figure([_row("msgc", 300.0, 40.0, 60.0)], tmp_path / "g.png")
    assert [ax.get_title() for ax in figs[-1].axes] == ["", ""]


@pytest.mark.parametrize("bad", [None, "x"])
def test_finite_helper_refuses_non_numbers(bad):
    from benchmarks.paper_table import _finite

    assert not _finite(bad) and not _finite(NAN) and not _finite(float("inf")) and _finite(3)
