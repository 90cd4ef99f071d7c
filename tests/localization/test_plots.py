"""Plots write real PNG files."""
from __future__ import annotations

import numpy as np

from src.localization.plots import plot_error_cdf, plot_trajectories


def test_cdf_and_trajectory_png(tmp_path):
    rng = np.random.default_rng(0)
    p = plot_error_cdf({"a": rng.uniform(0, 5, 30), "b": rng.uniform(0, 2, 30)}, tmp_path / "cdf.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    xy = np.cumsum(rng.normal(0, 1, (50, 2)), axis=0)
    q = plot_trajectories({"pdr": xy, "fused": xy * 0.9}, tmp_path / "sub" / "traj.png", gt_xy=xy[::10],
                          observations_xy=xy[::20])
    assert q.read_bytes()[:4] == b"\x89PNG"
    assert not [f for f in (tmp_path).rglob(".*") if f.is_file()]  # no temp files left behind
