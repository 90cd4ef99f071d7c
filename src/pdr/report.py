"""JSON report and trajectory plot of a PDR run (used by ``python -m src.pdr``)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from src.imu.recording import Recording
from src.pdr.evaluate import evaluate_pdr
from src.pdr.pipeline import PDRResult
from src.utils.io import atomic_write_json, atomic_write_with

__all__ = ["pdr_report", "plot_pdr", "write_outputs", "summary_line"]


def pdr_report(rec: Recording, res: PDRResult) -> dict[str, Any]:
    """JSON-able summary: recording, config, steps, distance, per-step table, ground-truth metrics."""
    ref = res.mdr_reference
    return {
        "recording": {"name": rec.name, "source": rec.source, "fs_hz": rec.fs, "samples": rec.n,
                      "duration_s": rec.duration, "sensors": [s for s in ("acc", "gyr", "mag") if getattr(rec, s) is not None],
                      "repairs": rec.meta.get("repairs", []), "reader": rec.meta.get("reader")},
        "config": res.config.to_dict() if res.config is not None else None,
        "heading_mode": res.heading_mode,
        "heading_offset_rad": res.heading_offset,
        "start_t": res.start_t,
        "mdr_reference": None if ref is None else {"m_ref_uT": ref.m_ref, "i_ref_deg": float(np.degrees(ref.i_ref)),
                                                   "t0": ref.t0, "t1": ref.t1, "source": ref.source},
        # None without a magnetometer (nothing to use), not 0 % "used"
        "magnetometer_used_fraction": float(np.mean(res.alpha)) if res.alpha.size and rec.mag is not None else None,
        "warnings": list(res.meta.get("warnings", [])),
        "steps": res.n_steps,
        "distance_m": res.distance,
        "start_xy": res.xy[0].tolist(),
        "end_xy": res.xy[-1].tolist(),
        "per_step": {"t": res.step_t.tolist(), "x": res.xy[1:, 0].tolist(), "y": res.xy[1:, 1].tolist(),
                     "heading_rad": res.heading.tolist(), "length_m": res.length.tolist(),
                     "heading_var_rad2": res.heading_var.tolist()},
        "ground_truth": evaluate_pdr(res, rec),
    }


def plot_pdr(rec: Recording, res: PDRResult, path: str | Path) -> Path:
    """Trajectory (east/north) with ground truth, plus heading and MDR flag over time (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw={"width_ratios": [1.2, 1]})
    ax.plot(res.xy[:, 0], res.xy[:, 1], "-", color="tab:blue", lw=1.5, label=f"PDR ({res.n_steps} steps)")
    ax.plot(*res.xy[0], "go", ms=8, label="start")
    ax.plot(*res.xy[-1], "rs", ms=7, label="end")
    if rec.gt_points is not None and len(rec.gt_points):
        g = rec.gt_points
        ax.plot(g[:, 1], g[:, 2], "k--o", ms=4, lw=1, label="ground truth")
        p = res.position_at(g[:, 0])
        for a, b in zip(p, g[:, 1:3]):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:red", lw=0.7)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{rec.name[:50]}  ({res.distance:.1f} m, heading {res.heading_mode})", fontsize=9)
    t = res.t_samples - res.t_samples[0]
    ax2.plot(t, np.degrees(np.unwrap(res.heading_samples)), lw=0.6, label="heading (deg)")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("heading, deg CCW from east")
    ax2.legend(loc="upper left", fontsize=8)
    if rec.mag is not None:
        # res.alpha is all zeros without a magnetometer (nothing to use): that is not "rejected" (the JSON's
        # magnetometer_used_fraction is None then, by the same test), so the band is drawn only with one.
        ax3 = ax2.twinx()
        ax3.fill_between(t, 0, 1 - res.alpha, color="tab:orange", alpha=0.3, step="pre",
                         label="magnetometer rejected")
        ax3.set_ylim(0, 4)
        ax3.set_yticks([])
        ax3.legend(loc="upper right", fontsize=8)
    else:
        ax2.text(0.99, 0.99, "no magnetometer", transform=ax2.transAxes, ha="right", va="top", fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    atomic_write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)
    return path


def write_outputs(rec: Recording, res: PDRResult, json_path: str | Path, plot: bool = True) -> dict[str, Any]:
    """Write the JSON report (atomic) and, next to it, ``<stem>_trajectory.png``; return the report.

    ``plot=False`` removes a previous run's ``<stem>_trajectory.png`` (so that no old figure sits
    beside the new report). The two are replaced as one set (:func:`src.utils.io.output_set`): a run
    that fails while writing leaves the previous report and figure as they were."""
    from src.utils.io import output_set

    json_path = Path(json_path)
    rep = pdr_report(rec, res)
    png = json_path.with_name(json_path.stem + "_trajectory.png")
    with output_set(stale=[] if plot or png.is_dir() else [png]) as stage:
        if plot:
            plot_pdr(rec, res, stage(png))
            rep["plot"] = str(png)
        atomic_write_json(stage(json_path), rep)
    rep["json"] = str(json_path)
    return rep


def summary_line(rep: dict[str, Any]) -> str:
    """Short human-readable summary of a report."""
    gt = rep.get("ground_truth", {})
    parts = [f"{rep['recording']['name']}: {rep['steps']} steps, {rep['distance_m']:.1f} m"]
    if "gt_steps" in gt:
        parts.append(f"step count error {gt['step_count_error']:+d} ({gt['step_count_error_pct']:+.1f} %)")
    if "distance_error_pct" in gt:
        parts.append(f"distance error {gt['distance_error_pct']:+.1f} %")
    if "loop_closure_pct" in gt:
        parts.append(f"loop closure {gt['loop_closure_m']:.2f} m ({gt['loop_closure_pct']:.1f} %)")
    if "p75_error_m" in gt:
        parts.append(f"error at GT points: mean {gt['mean_error_m']:.2f} m, p75 {gt['p75_error_m']:.2f} m")
    if rep.get("magnetometer_used_fraction") is not None:
        parts.append(f"magnetometer used {100 * rep['magnetometer_used_fraction']:.0f} % of samples")
    return "; ".join(parts)
