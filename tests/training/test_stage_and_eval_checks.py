"""The pretraining stage trains every layer and sees the run's input_norm; layers frozen at random
init, bad optimiser settings and eval limits that cover no query are one-line errors; the untrained
test runs in the run's precision; task, trainer and switch options (optimiser name, augmentation,
input_norm, precision, accelerator, test / test_before_fit) are checked before any work."""
from __future__ import annotations

import lightning as L
import pytest
import torch

from src.training import stages
from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import compose_cfg
from tests.training.test_train_e2e import COMMON, TINY, _cfg


def _quiet(**kw) -> L.Trainer:
    return L.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                     enable_progress_bar=False, enable_model_summary=False, **kw)


def test_pretraining_stage_trains_every_layer(tmp_path):
    """VGG16's trainable_from=conv5 is fine-tuning's: the stage (pretrain_stage.backbone) trains all of it."""
    cfg = compose_cfg("train", ["backbone=vgg16", "pretrain_stage=scenes"], tmp_path)
    st = stages.pretrain_stage_cfg(cfg)
    assert cfg.backbone.trainable_from == "conv5" and st.backbone.trainable_from is None
    assert st.backbone.name == "vgg16" and st.backbone._target_ == cfg.backbone._target_
    with torch.device("meta"):
        from hydra.utils import instantiate

        assert all(p.requires_grad for p in instantiate(st.backbone).parameters())
    paper = compose_cfg("train", ["experiment=paper_pitts30k", "backbone=vgg16", "data.root=/x", "places365_root=/y"],
                        tmp_path)
    assert stages.pretrain_stage_cfg(paper).backbone.trainable_from is None
    validate_train(paper)  # fine-tuning from the stage's weights may freeze conv1-conv4
    # set for the stage explicitly: honoured
    own = compose_cfg("train", ["backbone=vgg16", "pretrain_stage=scenes", "pretrain_stage.backbone.trainable_from=conv4"],
                      tmp_path)
    assert stages.pretrain_stage_cfg(own).backbone.trainable_from == "conv4"


@pytest.mark.parametrize("experiment,backbone", [("demo", "msgc"), ("paper_synthetic", "vgg16"),
                                                 ("paper_synthetic", "alexnet"), ("paper_synthetic", "msgc")])
def test_demo_and_paper_stages_freeze_as_before(experiment, backbone, tmp_path):
    """trainable_from is null in both experiments: the stage's backbone config is the run's, unchanged."""
    cfg = compose_cfg("train", [f"experiment={experiment}", f"backbone={backbone}"], tmp_path)
    assert cfg.backbone.trainable_from is None
    assert stages.pretrain_stage_cfg(cfg).backbone == cfg.backbone
    validate_train(cfg)


def test_frozen_layers_that_nothing_loads_are_one_line(tmp_path):
    for task in (["task=finetune"], ["task=pretrain"]):
        cfg = compose_cfg("train", task + ["backbone=vgg16"], tmp_path)
        with pytest.raises(DataError, match=r"backbone.trainable_from=conv5 freezes 24 layers of vgg16 "
                                            r"\(features.0 .. features.23\) that nothing loads") as err:
            validate_train(cfg)
        assert "\n" not in str(err.value) and "backbone.trainable_from=null" in str(err.value)
    for ok in (["backbone.trainable_from=null"], ["backbone.trainable_from=0"], ["pretrain_stage=scenes"],
               ["backbone.pretrained=true"]):
        validate_train(compose_cfg("train", ["backbone=vgg16", *ok], tmp_path))
    with pytest.raises(DataError, match="trainable_from=block3 freezes 3 layers of msgc"):
        validate_train(compose_cfg("train", ["backbone.trainable_from=block3"], tmp_path))


@pytest.mark.parametrize("override,message", [
    ("task.module.aggregator_lr_mult=-10", "task.module.aggregator_lr_mult=-10: expected a finite number > 0.0"),
    ("task.module.aggregator_lr_mult=0", "task.module.aggregator_lr_mult=0: expected a finite number > 0.0"),
    ("task.module.scheduler.step_size=0", "task.module.scheduler.step_size=0: expected an integer >= 1"),
    ("task.module.scheduler.gamma=0", "task.module.scheduler.gamma=0: expected a finite number > 0.0"),
])
def test_optimiser_settings_are_checked(override, message, tmp_path):
    with pytest.raises(DataError, match=message):
        validate_train(compose_cfg("train", TINY + [override], tmp_path))


def test_defaults_of_the_optimiser_pass(tmp_path):
    validate_train(compose_cfg("train", TINY + ["task.module.aggregator_lr_mult=10"], tmp_path))


def test_pretraining_stage_applies_the_runs_input_norm(tmp_path, tiny_city):
    from src.data.augment import InstanceColourNorm

    cfg = _cfg(tmp_path, tiny_city, ["experiment=demo", "pretrain_stage.task.image_size=[32,32]"])
    _, module = stages.build_pretrain(stages.pretrain_stage_cfg(cfg))
    assert isinstance(module.input_norm, InstanceColourNorm) and module.hparams.input_norm == {}
    x = torch.randn(2, 3, 32, 32) * 3 + 1.0  # a dark / tinted batch
    module.eval()
    with torch.no_grad():
        assert torch.allclose(module(x), module.head(module.backbone(InstanceColourNorm()(x))))
    plain = _cfg(tmp_path, tiny_city, ["pretrain_stage=scenes", "pretrain_stage.task.image_size=[32,32]"])
    assert plain.input_norm is None and stages.build_pretrain(stages.pretrain_stage_cfg(plain))[1].input_norm is None


def test_eval_limits_that_cover_no_query_are_one_line(tmp_path, tiny_city):
    """The split loaders yield database images first: a small limit saw no query, so no R@N at all."""
    cfg = _cfg(tmp_path, tiny_city, [])
    dm, module = stages.build_finetune(cfg, stages.place_sources(cfg.data))
    with pytest.raises(DataError, match=r"trainer.limit_test_batches=1 covers no query of the test split \(its loader "
                                        r"yields 132 database images, then 12 queries, in batches of 64\)"):
        stages.run_test(_quiet(limit_test_batches=1), module, dm)
    with pytest.raises(DataError, match="trainer.limit_val_batches=1 covers no query of the val split"):
        _quiet(limit_val_batches=1).validate(module, datamodule=dm, verbose=False)
    assert "test/R@1" in stages.run_test(_quiet(limit_test_batches=3), module, dm)  # 3 x 64 >= 144 images
    assert stages.run_test(_quiet(fast_dev_run=True), module, dm) == {}  # a smoke test: no R@N, no error


def test_untrained_test_runs_in_the_runs_precision(tmp_path):
    cfg = compose_cfg("train", TINY + ["trainer.precision=bf16-mixed"], tmp_path)
    assert stages.quiet_trainer(cfg).precision == "bf16-mixed"
    assert stages.quiet_trainer(compose_cfg("train", TINY, tmp_path)).precision == "32-true"


@pytest.mark.parametrize("overrides,message", [
    (["task.module.optimizer.name=foo"], "task.module.optimizer.name='foo': expected one of adam, adamw, sgd"),
    (["task=pretrain", "task.module.optimizer.name=foo"], "task.module.optimizer.name='foo': expected one of adam"),
    (["task.datamodule.augment={}", "task.datamodule.augment_target=foo"],
     "task.datamodule.augment_target='foo': expected one of all, queries"),
    (["task.datamodule.augment={bogus:1}"], r"task.datamodule.augment: unknown option\(s\) bogus \(valid: blur_prob, "
                                            r"blur_sigma_max, crop_ratio, crop_scale, exposure_std"),
    (["task.datamodule.augment={p_night:2}"], r"task.datamodule.augment=\{'p_night': 2\}: augment.p_night must lie "
                                              r"in \[0, 1\]"),
    (["task.datamodule.augment=foo"], "task.datamodule.augment='foo': expected null or a mapping"),
    (["task=pretrain", "task.datamodule.augment={bogus:1}"], r"task.datamodule.augment: unknown option\(s\) bogus"),
    (["input_norm=foo"], "input_norm='foo': expected null or a mapping of InstanceColourNorm options"),
    (["input_norm={bogus:1}"], r"input_norm: unknown option\(s\) bogus \(valid: eps, mean, norm_mean, norm_std, std\)"),
    (["input_norm={eps:0}"], r"input_norm=\{'eps': 0\}: .*eps > 0"),
    (["trainer.precision=abc"], "trainer.precision='abc': expected one of .*16-mixed.*bf16-mixed.*32-true"),
    (["trainer.accelerator=foo"], "trainer.accelerator='foo': expected one of auto, gpu, cpu"),
    (["+trainer.strategy=foo"], "trainer.strategy='foo': expected one of auto, ddp"),
    (["test=no"], "test='no': expected true or false"),
    (["test_before_fit=no"], "test_before_fit='no': expected true or false"),
    (["test_before_fit=1"], "test_before_fit=1: expected true or false"),
    # the pretraining stage's own options, named as such (they were checked only when the stage started)
    (["pretrain_stage=scenes", "pretrain_stage.task.module.optimizer.name=foo"],
     "pretrain_stage.task.module.optimizer.name='foo': expected one of adam, adamw, sgd"),
    (["pretrain_stage=scenes", "pretrain_stage.task.datamodule.augment={bogus:1}"],
     r"pretrain_stage.task.datamodule.augment: unknown option\(s\) bogus"),
    (["pretrain_stage=scenes", "pretrain_stage.trainer.max_epochs=1", "+pretrain_stage.trainer.precision=abc"],
     "pretrain_stage.trainer.precision='abc': expected one of"),
])
def test_task_trainer_and_switch_options_are_checked_before_any_work(overrides, message, tmp_path):
    """Each failed with a Hydra traceback once the work had begun (the optimiser only inside fit),
    or (test=no) counted as true."""
    base = COMMON if "task=pretrain" in overrides else TINY
    with pytest.raises(DataError, match=message) as err:
        validate_train(compose_cfg("train", base + overrides, tmp_path))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("overrides", [
    ["task.module.optimizer.name=Adam"], ["task.datamodule.augment={}", "task.datamodule.augment_target=queries"],
    ["task.datamodule.augment={crop_scale:null,p_night:0.5}"], ["input_norm={}"], ["input_norm={eps:0.05}"],
    ["trainer.precision=16"], ["trainer.precision=bf16-mixed"], ["trainer.accelerator=auto"], ["test=false"],
    ["test_before_fit=false"], ["task=pretrain", "task.datamodule.augment={}"], ["pretrain_stage=scenes"],
    ["trainer=ddp", "trainer.accelerator=cpu", "trainer.strategy=ddp_spawn"],
])
def test_valid_task_and_trainer_options_pass(overrides, tmp_path):
    validate_train(compose_cfg("train", (COMMON if "task=pretrain" in overrides else TINY) + overrides, tmp_path))


def test_a_trainer_flag_lightning_rejects_is_one_line(tmp_path):
    cfg = compose_cfg("train", TINY + ["+trainer.gradient_clip_algorithm=foo"], tmp_path)
    with pytest.raises(DataError, match=r"^trainer: `gradient_clip_algorithm` foo is invalid. Allowed algorithms: "
                                        r"\['value', 'norm'\].$"):
        stages.make_trainer(cfg)


def _eval_cfg_in_mode(monkeypatch, tmp_path, mode: str, overrides: list[str]):
    """``src.evaluate``'s config with HydraConfig set for ``mode`` (restored after the test)."""
    from hydra.core.hydra_config import HydraConfig

    monkeypatch.setattr(HydraConfig.instance(), "cfg", HydraConfig.instance().cfg)  # undone at teardown
    return compose_cfg("eval", [f"ckpt_path={tmp_path / 'no.ckpt'}", f"hydra.mode={mode}"] + overrides, tmp_path)


def test_a_fixed_eval_output_in_a_multirun_is_refused_before_any_work(monkeypatch, tmp_path):
    """``-m ckpt_path=A,B output=PATH``: every job would overwrite the same file (and combined.md would
    find no job's results.json); one line naming output, before the (here missing) checkpoint is read."""
    from src.training.eval_job import evaluate
    from src.utils.validate import check_sweep_output as _check_sweep_output, in_multirun as _in_multirun

    cfg = _eval_cfg_in_mode(monkeypatch, tmp_path, "MULTIRUN", [f"output={tmp_path / 'r.json'}"])
    assert _in_multirun()
    with pytest.raises(DataError, match=r"^output=.*r\.json: in a multirun \(-m\) every job would write this same "
                                        r"output.*each job writes into its own folder"):
        evaluate(cfg)
    assert not (tmp_path / "r.json").exists()
    inside = _eval_cfg_in_mode(monkeypatch, tmp_path, "MULTIRUN", [])
    inside.output = str(tmp_path / "out" / "r.json")   # in the job's own folder: distinct per job
    _check_sweep_output(inside)
    single = _eval_cfg_in_mode(monkeypatch, tmp_path, "RUN", [f"output={tmp_path / 'r.json'}"])
    assert not _in_multirun()
    _check_sweep_output(single)                         # a single run may write anywhere
    with pytest.raises(DataError, match="checkpoint not found"):
        evaluate(single)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without a CUDA device")
@pytest.mark.parametrize("overrides", [["trainer=gpu"], ["trainer.accelerator=cuda"],
                                       ["pretrain_stage=scenes", "+pretrain_stage.trainer.accelerator=cuda"]])
def test_a_missing_device_is_one_line_before_any_work(overrides, tmp_path):
    """``trainer=gpu`` on a CPU machine failed only once the city was prepared and the network built;
    the paper's GPU configs still pass :func:`validate_train` on any machine."""
    from src.training.validation import check_devices_present

    cfg = compose_cfg("train", TINY + overrides, tmp_path)
    validate_train(cfg)
    with pytest.raises(DataError, match=r"accelerator=(gpu|cuda): no such device on this machine \(use trainer=cpu"):
        check_devices_present(cfg)
    check_devices_present(compose_cfg("train", TINY + ["trainer.accelerator=auto"], tmp_path))
