"""benchmarks/bench_train.py: before/after settings of a training step, timed in one run."""
from __future__ import annotations

import json

from benchmarks.bench_train import build, main


def test_trainable_all_trains_every_layer():
    frozen = sum(not p.requires_grad for p in build("vgg16").parameters())
    assert frozen > 0  # the config's trainable_from=conv5
    assert all(p.requires_grad for p in build("vgg16", trainable_all=True).parameters())


def test_one_run_reports_every_setting(tmp_path, capsys):
    out = tmp_path / "bench_train.json"
    rows = main(["--models", "msgc", "alexnet", "--size", "32", "48", "--queries", "2", "--negs", "2",
                 "--repeats", "1", "--min-time", "0.01", "--threads", "1", "--trainable-all", "--output", str(out)])
    data = json.loads(out.read_text())
    assert [r["model"] for r in rows] == ["msgc", "alexnet"] == [r["model"] for r in data["rows"]]
    assert data["settings"][:2] == ["fp32", "cl"]
    for r in rows:
        assert r["images_per_step"] == 2 * (2 + 2)
        for s in data["settings"]:
            assert r[s]["step_s_best"] <= r[s]["step_s_median"]
            assert r[s]["triplets_per_s"] > 0 and r[s]["refresh_images_per_s"] > 0
    text = capsys.readouterr().out
    assert "all layers trained" in text and "| msgc |" in text and "| alexnet |" in text
