"""The third-party noise filter drops exactly the known lines and keeps every other record."""
from __future__ import annotations

import logging

from src.utils.quiet import quiet_third_party


def test_known_lightning_lines_dropped_others_kept(caplog):
    quiet_third_party()
    log = logging.getLogger("lightning.pytorch.trainer.connectors.checkpoint_connector")
    with caplog.at_level(logging.INFO, logger=log.name):
        log.info("`weights_only` was not set, defaulting to `False`.")
        log.info("Restoring states from the checkpoint path at x.ckpt")
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["Restoring states from the checkpoint path at x.ckpt"]
