"""Review round 10 (plots): the error-CDF figure meets its dashed p75 line at the value its legend quotes."""
from __future__ import annotations

import re

import numpy as np
import pytest

from src.localization.metrics import empirical_cdf, percentile, percentile_cdf
from src.localization.plots import plot_error_cdf


def _crossing(x, y, level):
    """x where the piecewise-linear curve through (x, y) (y non-decreasing) first reaches ``level``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    k = int(np.argmax(y >= level - 1e-12))
    if y[k] <= level + 1e-12 or k == 0:
        return float(x[k])
    return float(x[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (x[k] - x[k - 1]))


@pytest.mark.parametrize("errors", [[7.0], [1.0, 3.0], [0.9, 1.2, 1.05], [2.0, 2.0, 1.0, 5.0, 2.0],
                                    list(np.random.default_rng(3).uniform(0, 4, 6))])
def test_percentile_cdf_is_the_curve_that_percentile_inverts(errors):
    x, f = percentile_cdf(errors)
    assert f[0] == 0.0 and f[-1] == 1.0 and np.all(np.diff(f) > 0) and np.all(np.diff(x) >= 0)
    for q in (10.0, 50.0, 75.0, 95.0):
        assert _crossing(x, f, q / 100) == pytest.approx(percentile(errors, q))


def test_percentile_cdf_rejects_bad_input_and_empirical_cdf_stays_the_step_cdf():
    with pytest.raises(ValueError, match="no errors"):
        percentile_cdf([])
    with pytest.raises(ValueError, match="non-finite"):
        percentile_cdf([1.0, float("nan")])
    np.testing.assert_allclose(empirical_cdf([3.0, 1.0, 2.0])[1], [1 / 3, 2 / 3, 1.0])


def test_error_cdf_legend_value_is_where_the_curve_meets_the_dashed_line(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), close(fig))[1])
    # few points per curve, as in the semi-real ablation (2 held-out points x 3 seeds): the step CDF (i+1)/n
    # reached 0.75 at 1.085 while the legend said 1.00
    errs = {"A": np.array([0.41, 0.62, 0.80, 0.97, 1.085, 1.40]), "B": np.array([0.3, 2.0, 0.5])}
    plot_error_cdf(errs, tmp_path / "cdf.png", pooled=True)
    ax = figs[-1].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
    assert len(lines) == 2
    for label, ln in lines.items():
        name, value = re.fullmatch(r"(\w) \(pooled p75 = ([0-9.]+) m\)", label).groups()
        assert float(value) == pytest.approx(percentile(errs[name], 75), abs=0.005)   # the tables' value, unchanged
        assert _crossing(ln.get_xdata(), ln.get_ydata(), 0.75) == pytest.approx(percentile(errs[name], 75))
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert dashed and np.allclose(dashed[0].get_ydata(), 0.75)
    assert "linear-interpolated percentile" in ax.get_legend().get_title().get_text()


def test_error_cdf_single_point_and_no_marker(tmp_path):
    p = plot_error_cdf({"one": np.array([2.5]), "same": np.array([1.0, 1.0])}, tmp_path / "a.png")
    assert p.read_bytes()[:4] == b"\x89PNG"
    q = plot_error_cdf({"x": np.array([1.0, 2.0])}, tmp_path / "b.png", mark_percentile=None)
    assert q.read_bytes()[:4] == b"\x89PNG"
