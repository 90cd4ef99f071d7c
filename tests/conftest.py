"""Shared test fixtures: Hydra config composition and the tiny synthetic city."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


#: what the benchmark scripts set on import for a run as a script (``os.environ.setdefault``)
_SCRIPT_ENV = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def load_benchmark(script: str, monkeypatch, module_name: str | None = None):
    """Import ``benchmarks/<script>`` in the test process. The variables it sets on import are set first through
    ``monkeypatch``, to the value the script would keep, so that the end of the test restores the environment
    (review 10: before, they stayed set for every later test and the subprocesses those start)."""
    import importlib.util

    for var in _SCRIPT_ENV:
        monkeypatch.setenv(var, os.environ.get(var, "1"))
    spec = importlib.util.spec_from_file_location(module_name or script.removesuffix(".py"),
                                                  REPO / "benchmarks" / script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
CONF = REPO / "conf"
SHARED = (REPO / ".." / "shared").resolve()

torch.set_num_threads(min(2, os.cpu_count() or 1))


def compose_cfg(config_name: str, overrides: list[str], root: Path):
    """Compose a root config as the CLI would, with paths under ``root`` and HydraConfig set."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
    HydraConfig().set_config(cfg)
    with open_dict(cfg):
        del cfg["hydra"]  # its run-time fields (job.num, ...) exist only inside a real run
        cfg.paths.root_dir = str(root)
        cfg.paths.output_dir = str(root / "out")
        cfg.paths.data_dir = str(root / "data")
        cfg.paths.cache_dir = str(root / "cache")
        cfg.paths.log_dir = str(root / "logs")
    return cfg


@pytest.fixture(scope="session")
def tiny_city(tmp_path_factory) -> Path:
    """The `tiny` synthetic city, generated once per test session."""
    from src.data.synthetic import prepare

    root = tmp_path_factory.mktemp("city") / "tiny_seed0"
    prepare(root=root, preset="tiny", seed=0)
    return root


def scratch_project(root: Path, tiny_city: Path, city_dir: str = "tiny_seed0") -> Path:
    """A scratch project root for commands run as a user would: ``.venv`` and ``benchmarks/`` linked
    from the repository, the tiny city already in ``data/synthetic/<city_dir>``."""
    (root / ".venv").symlink_to(REPO / ".venv")
    (root / "benchmarks").symlink_to(REPO / "benchmarks")
    (root / "data" / "synthetic").mkdir(parents=True)
    (root / "data" / "synthetic" / city_dir).symlink_to(tiny_city)
    return root
