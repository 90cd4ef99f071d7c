"""Silence known, harmless third-party messages; every other warning stays visible.

Filtered (each seen on every run, none actionable for a user of this project):

* torch's ``isinstance(treespec, LeafSpec)`` FutureWarning, raised from inside Lightning;
* Lightning's "Tip: ... litlogger / litmodels" advertisements (INFO log records);
* Lightning's "number of training batches (n) is smaller than the logging interval" notice
  (tiny datasets and ``fast_dev_run``: the epoch-level figures are logged anyway);
* Lightning's "`weights_only` was not set, defaulting to `False`" INFO line, printed at every
  checkpoint save (dozens per run; our checkpoints load with ``weights_only=True`` regardless).
"""
from __future__ import annotations

import logging
import warnings

_TIPS = ("💡 Tip:", "`weights_only` was not set, defaulting to `False`")


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        try:
            msg = record.getMessage()
        except Exception:  # pragma: no cover - a malformed record is not ours to judge
            return True
        return not msg.startswith(_TIPS)


def quiet_third_party() -> None:
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)` is deprecated", category=FutureWarning)
    warnings.filterwarnings("ignore", message=r"The number of training batches \(\d+\) is smaller than the logging interval")
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero",
                 "lightning.pytorch", "lightning_fabric",
                 "lightning.pytorch.trainer.connectors.checkpoint_connector"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropTips) for f in logger.filters):
            logger.addFilter(_DropTips())
