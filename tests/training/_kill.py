"""Test helper: a callback that SIGKILLs its own process at the start of a given training step."""
from __future__ import annotations

import os
import signal

import lightning as L


class SigkillAt(L.Callback):
    def __init__(self, step: int):
        self.step = int(step)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            os.kill(os.getpid(), signal.SIGKILL)
