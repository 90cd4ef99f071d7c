"""src.demo's last stage (demo_stage) in a multirun job folder and with the demo's own folders.

A job of ``python -m src.demo -m seed=1,...`` lives in ``<num>_<override_dirname>``: its checkpoint and
output paths hold ``=`` and ``,``, which must reach the localize config as themselves; the stage caches
under the demo's ``paths.cache_dir``."""
from __future__ import annotations

from omegaconf import open_dict

from tests.conftest import REPO, compose_cfg


def test_demo_stage_in_a_multirun_job_folder_with_the_demos_cache(tmp_path, tiny_city):
    from hydra import initialize_config_dir

    from src.localization.cli import demo_stage
    from src.localization.observer import load_database
    from tests._own_data import write_tiny_checkpoint

    job = tmp_path / "multiruns" / "0_seed=1,trainer.max_epochs=3"
    ckpt = write_tiny_checkpoint(job / "checkpoints" / "epoch=1-step=10.ckpt", load_database(tiny_city).paths[::3])
    cfg = compose_cfg("demo", [f"data.root={tiny_city}", "+localize_walks=1"], tmp_path)
    with open_dict(cfg):
        cfg.paths.output_dir = str(job)
        cfg.paths.cache_dir = str(tmp_path / "my cache")
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        rep = demo_stage(cfg, str(ckpt), ("walk=short", "walk.length_m=120", "vpr.image_size=[48,64]"))
    assert rep["ckpt_path"] == str(ckpt) and rep["data_root"] == str(tiny_city)
    assert (job / "localize" / "localize.json").is_file()
    assert any((tmp_path / "my cache" / "localize_db").iterdir())  # the demo's cache, not <root>/.cache
    assert not (tmp_path / ".cache").exists()
