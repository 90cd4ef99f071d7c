"""Review round 10 (plots): the PDR trajectory figure and a recording without a magnetometer."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from src.pdr.report import pdr_report, plot_pdr
from tests.pdr.synthetic_walk import synthetic_walk


def _figure_labels(monkeypatch, rec, res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    plot_pdr(rec, res, path)
    assert path.is_file() and figs
    fig = figs[-1]
    labels = [a.get_label() for ax in fig.axes for a in (*ax.collections, *ax.lines)]
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    return labels, texts


def test_plot_pdr_draws_no_rejected_band_without_magnetometer(tmp_path, monkeypatch):
    rec = dataclasses.replace(synthetic_walk(duration_s=8.0), mag=None)
    res = run_pdr(rec, PDRConfig())
    assert np.all(res.alpha == 0)                      # nothing to use: not "rejected"
    assert pdr_report(rec, res)["magnetometer_used_fraction"] is None
    labels, texts = _figure_labels(monkeypatch, rec, res, tmp_path / "nomag.png")
    assert "magnetometer rejected" not in labels
    assert "no magnetometer" in texts


def test_plot_pdr_keeps_rejected_band_with_magnetometer(tmp_path, monkeypatch):
    rec = synthetic_walk(duration_s=8.0)
    res = run_pdr(rec, PDRConfig())
    labels, texts = _figure_labels(monkeypatch, rec, res, tmp_path / "mag.png")
    assert "magnetometer rejected" in labels
    assert "no magnetometer" not in texts


def test_folder_cdf_pooled_p75_is_where_the_curve_meets_the_dashed_line(tmp_path, monkeypatch):
    """pdr_folder_cdf.png quoted np.percentile's p75 but drew the step CDF (i+1)/n, which with few points
    reaches 0.75 further right (1.488 for a legend's 1.46 m). The curve is now the CDF that percentile inverts."""
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from src.pdr.folder import _plot_cdf
    from tests.localization.test_plots_review10 import _crossing

    def row(errors):
        return {"method": "PDR", "heading_mode": "absolute", "errors_m": errors, "steps": 1, "distance_m": 1.0,
                "p50_m": float(np.median(errors)), "p75_m": float(np.percentile(errors, 75)), "max_m": max(errors)}

    rows = [row([0.2, 0.9, 1.3]), row([0.5, 1.46, 1.6, 2.4])]
    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    _plot_cdf(rows, tmp_path / "cdf.png")
    ax = figs[-1].axes[0]
    (ln,) = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
    pooled = float(np.percentile(rows[0]["errors_m"] + rows[1]["errors_m"], 75))
    assert float(re.search(r"p75 of all points ([0-9.]+) m", ln.get_label()).group(1)) == pytest.approx(pooled, abs=0.005)
    assert _crossing(ln.get_xdata(), ln.get_ydata(), 0.75) == pytest.approx(pooled)
    assert any(l.get_linestyle() == "--" and np.allclose(l.get_ydata(), 0.75) for l in ax.get_lines())
    assert "linear-interpolated percentile" in ax.get_legend().get_title().get_text()
