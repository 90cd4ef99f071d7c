"""``python -m src.localize``: localisation end to end (conf/localize.yaml).

* default: simulated walks through the city's test district, MSGC-NetVLAD (``ckpt_path=``, any
  backbone; or ``vpr=oracle|simulated``) in the loop, the paper's ablation
  (:func:`src.localization.cli.run_walks`);
* ``recording=IMU photos=DIR database=DIR``: a real walk with photos (``src.localization.recorded``);
* ``recording=IMU``: the semi-real ablation (real IMU, simulated candidates; ``src.localization.semireal``);
  with ``candidates=measured ckpt_path=CKPT`` the lists are the checkpoint's measured retrievals
  (``src.localization.measured``).

A multirun (``-m ckpt_path=A,B`` or ``walk.condition=day,sunset,night``) writes one combined table.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from src.utils.errors import DataError
from src.utils.runtime import cli_errors


def localize(cfg: DictConfig) -> dict:
    from src.localization.cli import mode_of

    mode = mode_of(cfg)
    if mode == "recorded":
        if not (cfg.get("recording") and cfg.get("photos") and cfg.get("database")):
            raise DataError(None, "a real walk needs recording=, photos= and database= together")
        try:
            from src.localization.recorded import run
        except ImportError:
            raise DataError(None, "real walks with photos (src.localization.recorded) are not available in "
                                  "this version") from None
        return run(cfg)
    if mode == "measured":
        from src.localization.measured import run_measured

        return run_measured(cfg)
    if mode == "semireal":
        if cfg.get("candidates", "simulated") != "simulated":
            raise DataError(None, f"candidates must be simulated or measured, got {cfg.candidates!r}")
        from src.localization.cli import semireal

        return semireal(cfg)
    from src.localization.cli import run_walks

    return run_walks(cfg)


@hydra.main(version_base="1.3", config_path="../conf", config_name="localize")
@cli_errors
def main(cfg: DictConfig) -> float:
    rep = localize(cfg)
    m = rep.get("methods") or rep.get("main", {}).get("methods", {})
    ges = m.get("PDR-VPR (GES)", {})
    return float(ges.get("steps_p75_mean", ges.get("p75_mean", float("nan"))))


if __name__ == "__main__":
    main()
