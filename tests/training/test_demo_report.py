"""The demo's R@N table reads the training result's stages by their names."""
from __future__ import annotations

from src.training.report import report


def _result(**extra):
    return {"data": "synthetic", "metrics": {"test/R@1": 30.0, "test/R@5": 60.0}, "timings_s": {"fit": 1.0},
            "output_dir": "/out", "best_checkpoint": "/out/best.ckpt", **extra}


def test_rows_untrained_pretrained_trained():
    text = report(_result(untrained_metrics={"test/R@1": 10.0, "test/R@5": 20.0},
                          pretrained_metrics={"test/R@1": 25.0, "test/R@5": 50.0}, pretrain={"metrics": {}}), 2.0)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "MSGC" not in line]
    assert rows == ["| untrained (random init, k-means NetVLAD) | 10.0 | 20.0 |",
                    "| after pretraining, before fine-tuning | 25.0 | 50.0 |",
                    "| trained (pretraining + fine-tuning) | 30.0 | 60.0 |"]
    assert "R@1 gain from training: +20.0 points" in text and "Best checkpoint: /out/best.ckpt" in text


def test_without_a_pretraining_stage_there_is_no_pretrained_row():
    text = report(_result(untrained_metrics={"test/R@1": 10.0, "test/R@5": 20.0}), 2.0)
    assert "after pretraining" not in text and "| trained | 30.0 | 60.0 |" in text


def test_the_report_names_the_city_and_how_to_evaluate_on_it_again():
    text = report(_result(data_root="/data/synthetic/demo_seed0"), 2.0)
    assert "City:          /data/synthetic/demo_seed0" in text
    assert ("Evaluate again on this city: .venv/bin/python -m src.evaluate ckpt_path=/out/best.ckpt "
            "data.root=/data/synthetic/demo_seed0") in text
