"""The tests that load a benchmark script in-process leave the environment as they found it.

bench_pdr.py, bench_render.py, oxford_positions.py and ilc_baseline.py run ``os.environ.setdefault(
"OMP_NUM_THREADS" / "NUMBA_NUM_THREADS", "1")`` on import, as scripts should; loaded inside the test process
(before) that stayed set for every later test and every subprocess those start. The loaders now set them
through monkeypatch first, so a test's end restores them."""
from __future__ import annotations

import os

import pytest

VARS = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")


def _loaders():
    from tests.pdr import test_ilc_baseline, test_oxford_positions, test_scoring_review7
    from tests import test_bench_args, test_bench_review7

    return [
        ("test_bench_review7 bench_pdr", lambda mp: test_bench_review7._load("bench_pdr.py", mp)),
        ("test_bench_review7 bench_render", lambda mp: test_bench_review7._load("bench_render.py", mp)),
        ("test_bench_review7 oxford_positions", lambda mp: test_bench_review7._load("oxford_positions.py", mp)),
        ("test_bench_args bench_pdr", lambda mp: test_bench_args._load("bench_pdr.py", mp)),
        ("test_bench_args bench_render", lambda mp: test_bench_args._load("bench_render.py", mp)),
        ("test_oxford_positions", test_oxford_positions._mod),
        ("test_ilc_baseline", test_ilc_baseline._mod),
        ("test_scoring_review7", test_scoring_review7._ilc_baseline),
    ]


@pytest.mark.parametrize("unset", [True, False], ids=["unset", "set-to-3"])
def test_loading_a_benchmark_script_leaves_the_environment_as_it_was(monkeypatch, unset):
    for var in VARS:
        if unset:
            monkeypatch.delenv(var, raising=False)
        else:
            monkeypatch.setenv(var, "3")
    before = {v: os.environ.get(v) for v in VARS}
    for name, load in _loaders():
        with pytest.MonkeyPatch.context() as mp:  # one test's monkeypatch
            load(mp)
            during = {v: os.environ.get(v) for v in VARS}
            assert during == {v: "1" if unset else "3" for v in VARS}, name  # what the script itself keeps
        assert {v: os.environ.get(v) for v in VARS} == before, f"{name} leaked {during}"
