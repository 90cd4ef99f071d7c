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
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.utils.runtime import cli_errors


@hydra.main(version_base="1.3", config_path="../../conf", config_name="localize")
@cli_errors
def main(cfg: DictConfig) -> float:
    """An alias of ``python -m src.localize recording=...`` (:func:`src.localization.cli.semireal`)."""
    from src.localization.cli import semireal
    from src.localization.semireal import DEFAULT_METHOD

    rep = semireal(cfg)
    if "mean" in rep:  # a folder of recordings
        return float(rep["mean"][f"{float(cfg.p):g}"][DEFAULT_METHOD])
    return float(rep["main"]["methods"][DEFAULT_METHOD]["p75_mean"])


if __name__ == "__main__":
    main()
