"""Figures for localisation results: error CDFs of several methods and trajectory plots.

Uses matplotlib's non-interactive Agg backend; files are written atomically.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from src.localization.metrics import percentile, percentile_cdf
from src.utils.io import atomic_write_with, remove_previous_outputs  # the latter re-exported (file management)

__all__ = ["plot_error_cdf", "plot_trajectories", "plot_city_walk", "remove_previous_outputs"]


def _figure():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def finish_plan_view(fig, ax, path: str | Path, title: str, legend_fontsize: int = 7, grid: bool = True) -> Path:
    """Label a plan view (east/north in metres), add title and legend, and write it atomically."""
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    if grid:
        ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=legend_fontsize, loc="best")
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    return Path(path)


def plot_error_cdf(errors_by_method: Mapping[str, np.ndarray], path: str | Path, title: str = "Error CDF",
                   mark_percentile: float | None = 75.0, pooled: bool = False) -> Path:
    """Write the error CDF of each method (PNG or any matplotlib format).

    The curve of a method is :func:`~src.localization.metrics.percentile_cdf`: the sorted errors at fractions
    ``i / (n - 1)`` joined by straight lines, the CDF that the tables' percentile (numpy's linear
    interpolation, :func:`~src.localization.metrics.percentile`) inverts. So the value in the legend is where the
    curve meets the dashed line, also with the few points of a semi-real ablation (a step CDF ``(i + 1) / n``
    would cross it further right). The legend's title says so.

    Parameters
    ----------
    errors_by_method : method name -> errors (m).
    path : output file.
    title : figure title.
    mark_percentile : draw a horizontal line at this percentile and put each method's value in
        the legend (None: no marker).
    pooled : the errors pool several walks / seeds: the legend says "pooled p75" (the p75 of all the
        errors together, not the tables' mean of each walk's p75).
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    try:
        for name, err in errors_by_method.items():
            x, f = percentile_cdf(err)
            label = name
            if mark_percentile is not None:
                stat = f"{'pooled ' if pooled else ''}p{mark_percentile:g}"
                label = f"{name} ({stat} = {percentile(err, mark_percentile):.2f} m)"
            ax.plot(np.concatenate([[0.0], x]), np.concatenate([[0.0], f]), label=label)
        if mark_percentile is not None:
            ax.axhline(mark_percentile / 100.0, color="0.6", lw=0.8, ls="--")
        ax.set_xlabel("horizontal error (m)")
        ax.set_ylabel("fraction of points (linear between sorted errors)")
        ax.set_ylim(0, 1.02)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        ax.set_title(title)
        legend_title = None if mark_percentile is None else \
            f"p{mark_percentile:g}: linear-interpolated percentile, where a curve meets the dashed line"
        ax.legend(loc="lower right", fontsize=8, title=legend_title, title_fontsize=7)
        fig.tight_layout()
        atomic_write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    finally:
        plt.close(fig)
    return Path(path)


def plot_trajectories(trajectories: Mapping[str, np.ndarray], path: str | Path, gt_xy: np.ndarray | None = None,
                      observations_xy: np.ndarray | None = None, title: str = "Trajectories") -> Path:
    """Write a plan view (east/north, metres) of trajectories with ground-truth points.

    Parameters
    ----------
    trajectories : name -> (S, 2) positions.
    path : output file.
    gt_xy : (P, 2) ground-truth points (drawn as numbered black markers).
    observations_xy : (O, 2) points where visual observations were simulated / taken.
    title : figure title.
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    try:
        for name, xy in trajectories.items():
            xy = np.asarray(xy, dtype=np.float64)
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=name)
        if gt_xy is not None:
            g = np.asarray(gt_xy, dtype=np.float64).reshape(-1, 2)
            ax.plot(g[:, 0], g[:, 1], "k--", lw=0.6, alpha=0.5)
            ax.scatter(g[:, 0], g[:, 1], c="k", s=18, zorder=5, label="ground truth")
            for i, (x, y) in enumerate(g):
                ax.annotate(str(i + 1), (x, y), textcoords="offset points", xytext=(3, 3), fontsize=7)
        if observations_xy is not None and len(observations_xy):
            o = np.asarray(observations_xy, dtype=np.float64).reshape(-1, 2)
            ax.scatter(o[:, 0], o[:, 1], marker="s", facecolors="none", edgecolors="r", s=60, zorder=6,
                       label="visual observation")
        ax.set_aspect("equal", adjustable="datalim")
        finish_plan_view(fig, ax, path, title, legend_fontsize=8)
    finally:
        plt.close(fig)
    return Path(path)


def plot_city_walk(city, walk, trajectories: Mapping[str, np.ndarray], recognised, path: str | Path,
                   db_xy: np.ndarray | None = None, title: str = "Walk") -> Path:
    """Plan view of a simulated walk on the city map (as the paper's Figs. 3-4).

    Facades (grey), database positions (light dots), the true route (black), each method's
    trajectory, and the beacons: recognised (rank 1 within 25 m) red, unrecognised green.
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7.0, 7.0))
    try:
        lo = walk.xy.min(0) - 30
        hi = walk.xy.max(0) + 30
        a, b = city.seg_a, city.seg_b
        sel = np.all((np.minimum(a, b) < hi) & (np.maximum(a, b) > lo), axis=1)
        for (x0, y0), (x1, y1) in zip(a[sel], b[sel]):
            ax.plot([x0, x1], [y0, y1], color="0.75", lw=1.0, zorder=1)
        if db_xy is not None and len(db_xy):
            d = np.asarray(db_xy)
            m = np.all((d > lo) & (d < hi), axis=1)
            ax.scatter(d[m, 0], d[m, 1], s=3, c="0.6", zorder=2, label="database images")
        ax.plot(walk.xy[:, 0], walk.xy[:, 1], "k-", lw=1.6, zorder=3, label="truth")
        for name, xy in trajectories.items():
            xy = np.asarray(xy, dtype=np.float64)
            ax.plot(xy[:, 0], xy[:, 1], lw=1.0, zorder=4, label=name)
        rec = np.asarray(recognised, dtype=bool)
        bx = np.array([bb.xy for bb in walk.beacons]).reshape(-1, 2)
        if len(bx):
            ax.scatter(bx[rec, 0], bx[rec, 1], marker="o", c="red", s=30, zorder=6, label="beacon recognised")
            ax.scatter(bx[~rec, 0], bx[~rec, 1], marker="o", c="limegreen", s=30, zorder=6,
                       label="beacon not recognised")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        finish_plan_view(fig, ax, path, title, grid=False)
    finally:
        plt.close(fig)
    return Path(path)
