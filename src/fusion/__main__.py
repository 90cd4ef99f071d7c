"""``python -m src.fusion recording=PATH [p=0.7 seeds=20 output=DIR]``: semi-real fusion ablation.

``recording=FOLDER`` runs every IMU log under the folder (plain or .xz) and prints the table of
means over the logs, a per-log table and the checks of issue 11 (``ablation_all.json``).

Prints the markdown table of 75th-percentile errors (PDR, MDR-PDR, the paper's PDR-VPR without
GES (top1 / voted) and with GES, the default extended filter ``PDR-VPR (EKF)``, the particle
filter and the offline RTS-smoothed EKF; mean ± std over seeds, one column per rank-1
probability ``ps`` plus the oracle) and writes ``ablation.json``, ``error_cdf.png`` and ``trajectories.png`` to ``output``
(default: the Hydra run directory). Any field of ``conf/fusion/default.yaml`` or ``sim`` can be
overridden, e.g. ``fusion.heading_rw=0.05 sim.obs_every=3`` (the extended filters' rows);
``fusion=paper fusion.gamma=3`` sets the paper rows' parameters instead; ``ext_base=PDR`` fuses the
extended filters with the PDR without MDR.

An alias of ``python -m src.localize recording=...`` (the same dispatch, :func:`src.localize.localize`):
``candidates=measured ckpt_path=CKPT`` and ``photos=DIR database=DIR`` run those modes as there.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.utils.runtime import cli_errors


def objective(cfg: DictConfig, rep: dict) -> float:
    """The value the alias returns (a sweeper's objective): the default fusion's p75 -- the mean over the
    logs of a folder at ``p``, a single log's mean over seeds, ``candidates=measured``'s mean -- else the
    GES p75 that ``python -m src.localize`` returns."""
    from src.localization.semireal import DEFAULT_METHOD

    mean = rep.get("mean")
    if isinstance(mean, dict) and DEFAULT_METHOD in (mean.get(f"{float(cfg.p):g}") or {}):  # a folder of logs
        return float(mean[f"{float(cfg.p):g}"][DEFAULT_METHOD])
    m = rep.get("methods") or (rep.get("main") or {}).get("methods") or {}
    if "p75_mean" in (m.get(DEFAULT_METHOD) or {}):
        return float(m[DEFAULT_METHOD]["p75_mean"])
    ges = m.get("PDR-VPR (GES)") or {}
    return float(ges.get("steps_p75_mean", ges.get("p75_mean", float("nan"))))


@hydra.main(version_base="1.3", config_path="../../conf", config_name="localize")
@cli_errors
def main(cfg: DictConfig) -> float:
    """An alias of ``python -m src.localize recording=...``: the same dispatch (:func:`src.localize.localize`),
    so ``candidates=``, ``photos=`` / ``database=`` and every other option behave as there."""
    from src.localization.cli import mode_of
    from src.localize import localize
    from src.utils.errors import DataError

    if mode_of(cfg) == "walks":  # an alias for recordings, not the simulated walks
        raise DataError(None, "recording is required: python -m src.fusion recording=PATH (an IMU recording "
                              "with ground-truth points; python -m src.localize runs the simulated walks)")
    return objective(cfg, localize(cfg))


if __name__ == "__main__":
    main()
