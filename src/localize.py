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


#: options the semi-real ablation with simulated candidates (``recording=`` alone) does not read -> who reads them
UNUSED_IN_SEMIREAL = {"ckpt_path": "candidates=measured, the simulated walks (no recording=) and a real walk with photos",
                      "measured_retrievals": "candidates=measured"}


def localize(cfg: DictConfig) -> dict:
    """Dispatch on :func:`src.localization.cli.mode_of`, after the checks every mode shares: the true/false
    options (:func:`src.localization.cli.check_flags`), the IMU reader options of ``python -m src.pdr``
    (``allow_gaps``, ``max_gap_s``, ``units``, ``acc_unit`` / ``gyr_unit`` / ``mag_unit``:
    :func:`src.imu.loader.reader_kwargs`, read by every mode with a recording), and a ``ckpt_path`` /
    ``measured_retrievals`` that the semi-real ablation with simulated candidates would ignore (one line, not
    the simulator's table under the name of a checkpoint that was never read)."""
    from src.imu.loader import reader_kwargs
    from src.localization.cli import check_flags, mode_of

    check_flags(cfg)
    reader_kwargs(cfg)   # allow_gaps=no: one line, whichever mode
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
        for key, used_by in UNUSED_IN_SEMIREAL.items():
            if cfg.get(key):
                raise DataError(None, f"{key}={cfg.get(key)}: not used with recording= and candidates=simulated (it is "
                                      f"read by {used_by}); add candidates=measured or drop {key}")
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
