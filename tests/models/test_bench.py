"""Smoke test of the benchmark runner (figures themselves are printed by `python -m src.bench`)."""
from __future__ import annotations

import torch

from src.models.speed import markdown, run_benchmark


def test_run_benchmark_records_every_setting():
    n = torch.get_num_threads()
    try:
        res = run_benchmark(["msgc", "msgc-fused"], sizes=[(64, 64)], batches=[1, 2],
                            formats=["nchw", "channels_last"], dtypes=["fp32"], threads=1, repeats=2,
                            min_time=0.01, warmup=1, verbose=False)
    finally:
        torch.set_num_threads(n)
    assert len(res) == 2 * 2 * 2
    for r in res:
        assert r["images_per_s"] > 0 and r["iterations"] >= 2
        assert r["sec_per_batch"] <= r["median_sec_per_batch"]
    table = markdown(res)
    assert "| msgc-fused |" in table and "64x64 b2 CL fp32" in table
