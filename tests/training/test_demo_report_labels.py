"""The demo's report names the backbone it trained and prints an "Evaluate again" command that a shell
and Hydra read back as the checkpoint's and city's paths, a multirun job folder's ``=`` and ``,`` included."""
from __future__ import annotations

import shlex

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from src.training.report import report


def _result(**extra):
    return {"data": "synthetic", "metrics": {"test/R@1": 30.0, "test/R@5": 60.0}, "timings_s": {"fit": 1.0},
            "output_dir": "/out", "best_checkpoint": "/out/best.ckpt", **extra}


@pytest.mark.parametrize("backbone, label", [("alexnet", "AlexNet-NetVLAD"), ("msgc", "MSGC-NetVLAD"),
                                             ("vgg16", "VGG16-NetVLAD")])
def test_the_table_names_the_backbone(backbone, label):
    text = report(_result(backbone=backbone), 1.0)
    assert f"| {label} | R@1 | R@5 |" in text.splitlines()


def test_the_evaluate_command_of_a_multirun_job_reads_back():
    ckpt = "/logs/demo/multiruns/2026-12-17_17-00-00/0_seed=1,trainer.max_epochs=3/checkpoints/epoch=1-step=10.ckpt"
    root = "/data/my city's/demo_seed0"
    text = report(_result(best_checkpoint=ckpt, data_root=root), 1.0)
    (line,) = [ln for ln in text.splitlines() if ln.startswith("Evaluate again on this city: ")]
    args = shlex.split(line.split(": ", 1)[1])
    assert args[:3] == [".venv/bin/python", "-m", "src.evaluate"]
    parser = OverridesParser.create()
    got = {o.key_or_group: o.value() for o in parser.parse_overrides(args[3:])}
    assert got == {"ckpt_path": ckpt, "data.root": root}
