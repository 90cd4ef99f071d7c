"""Bad-input catalogue of the VPR entry points (train, evaluate, export, complexity, synthetic city).

Each case runs the entry point's ``main()`` in-process with the bad option appended and asserts
exit code 2 and exactly one ``error:`` line naming the key or the file. ``{ckpt:KIND}`` and
``{pitts:VARIANT}`` in an argument are replaced by the fixtures of ``conftest.py``; ``{tmp}`` by
the case's scratch folder, ``{file}`` by a regular file in it.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.reliability._cli import assert_one_line_error, run_cli

P = pytest.param

TRAIN_CASES = [
    P(["trainer.max_epochs=abc"], "trainer.max_epochs", id="max_epochs-abc"),
    P(["trainer.max_epochs=-5"], "trainer.max_epochs", id="max_epochs-negative"),
    P(["trainer.devices=0"], "trainer.devices", id="devices-0"),
    P(["trainer.log_every_n_steps=0"], "trainer.log_every_n_steps", id="log_every-0"),
    P(["trainer.limit_train_batches=2.5"], "trainer.limit_train_batches", id="limit-2.5"),
    P(["trainer.check_val_every_n_epoch=0"], "trainer.check_val_every_n_epoch", id="val_every-0"),
    P(["seed=abc"], "seed", id="seed-abc"),
    P(["task.datamodule.batch_size=-1"], "task.datamodule.batch_size", id="batch_size--1"),
    P(["task.datamodule.batch_size=0"], "task.datamodule.batch_size", id="batch_size-0"),
    P(["task.datamodule.batch_size=2.5"], "task.datamodule.batch_size", id="batch_size-float"),
    P(["task.datamodule.eval_batch_size=0"], "task.datamodule.eval_batch_size", id="eval_batch_size-0"),
    P(["task.datamodule.num_workers=-1"], "task.datamodule.num_workers", id="num_workers--1"),
    P(["task.datamodule.max_train_queries=0"], "task.datamodule.max_train_queries", id="max_train_queries-0"),
    P(["task.datamodule.on_error_train=ignore"], "task.datamodule.on_error_train", id="on_error_train"),
    P(["task.datamodule.on_error_eval=maybe"], "task.datamodule.on_error_eval", id="on_error_eval"),
    P(["task.datamodule.mining.pos_thr=-1"], "task.datamodule.mining.pos_thr", id="pos_thr-negative"),
    P(["task.datamodule.mining.neg_thr=5"], "mining.neg_thr", id="neg_thr-below-pos_thr"),
    P(["task.datamodule.mining.num_negs=0"], "task.datamodule.mining.num_negs", id="num_negs-0"),
    P(["task.image_size=[8,8]"], "task.image_size", id="image_size-8x8"),
    P(["task.image_size=[120]"], "task.image_size", id="image_size-one-value"),
    P(["task.image_size=abc"], "task.image_size", id="image_size-abc"),
    P(["task.module.loss.margin=0"], "task.module.loss.margin", id="margin-0"),
    P(["task.module.loss.margin=abc"], "task.module.loss.margin", id="margin-abc"),
    P(["task.module.refresh_every=0"], "task.module.refresh_every", id="refresh_every-0"),
    P(["task.module.bn_query_frac=1.5"], "task.module.bn_query_frac", id="bn_query_frac-1.5"),
    P(["task.module.bn_mode=foo"], "task.module.bn_mode", id="bn_mode-foo"),
    P(["task.module.recall_ns=[0]"], "task.module.recall_ns", id="recall_ns-0"),
    P(["task.module.optimizer.lr=-1"], "task.module.optimizer.lr", id="lr-negative"),
    P(["task.module.optimizer.momentum=2"], "task.module.optimizer.momentum", id="momentum-2"),
    P(["task.netvlad_init.num_images=0"], "task.netvlad_init.num_images", id="netvlad_init-0"),
    P(["callbacks.last_checkpoint.every_n_train_steps=-1"], "every_n_train_steps", id="last_ckpt-steps"),
    P(["backbone.trainable_from=conv9"], "trainable_from", id="trainable_from-conv9"),
    P(["ckpt_path={ckpt:missing}"], "nowhere.ckpt", id="resume-missing"),
    P(["ckpt_path={ckpt:garbage}"], "garbage.ckpt", id="resume-garbage-file"),
    P(["ckpt_path={ckpt:vgg16}"], "backbone 'vgg16'", id="resume-other-backbone"),
    P(["ckpt_path={ckpt:pretrain}"], "pretraining checkpoint", id="resume-pretrain-kind"),
    P(["ckpt_path={ckpt:finetune}"], "weights-only checkpoint", id="resume-weights-only"),
    P(["backbone.init_from={ckpt:garbage}"], "garbage.ckpt", id="init_from-garbage"),
    P(["backbone.init_from={ckpt:missing}"], "nowhere.ckpt", id="init_from-missing"),
    P(["backbone.init_from={ckpt:vgg16}"], "backbone 'vgg16'", id="init_from-other-backbone"),
    P(["data=pitts30k"], "data.root", id="pitts-root-not-set"),
    P(["data=pitts30k", "data.root={tmp}/nowhere"], "nowhere", id="pitts-root-missing"),
    P(["data=pitts30k", "data.root={pitts:renamed}"], "utmQ", id="pitts-field-renamed"),
    P(["data=pitts30k", "data.root={pitts:reordered_wrong_type}"], "dbImageFns", id="pitts-field-wrong-type"),
    P(["data=pitts30k", "data.root={pitts:garbage_mat}"], "pitts30k_test.mat", id="pitts-garbage-mat"),
    P(["data=pitts30k", "data.root={pitts:missing_test}"], "pitts30k_test.mat", id="pitts-missing-split"),
    P(["data=pitts30k", "data.root={pitts:no_train_positives}"], "pitts30k_train.mat",
      id="pitts-train-without-positives"),
    P(["task=pretrain", "data=pitts30k", "data.root={pitts:ok}"], "task=pretrain", id="pretrain-without-scenes"),
]

EVAL_CASES = [
    P(["ckpt_path={ckpt:missing}"], "nowhere.ckpt", id="ckpt-missing"),
    P(["ckpt_path={ckpt:garbage}"], "garbage.ckpt", id="ckpt-garbage"),
    P(["ckpt_path={ckpt:pretrain}"], "pretraining checkpoint", id="ckpt-pretrain-kind"),
    P(["ckpt_path={ckpt:plain}"], "plain state dict", id="ckpt-plain-kind"),
    P(["output={file}/results.json"], "is a file", id="output-parent-is-file"),
    P(["output={tmp}/adir.json"], "is a folder", id="output-is-folder"),
    P(["output={tmp}/results.txt"], "results.txt", id="output-not-json"),
    P(["batch_size=0"], "batch_size", id="batch_size-0"),
    P(["num_workers=-2"], "num_workers", id="num_workers-negative"),
    P(["image_size=[8,8]"], "image_size", id="image_size-8x8"),
    P(["query_resize=10"], "query_resize", id="query_resize-10"),
    P(["pca_dim=0"], "pca_dim", id="pca_dim-0"),
    P(["pca_dim=abc"], "pca_dim", id="pca_dim-abc"),
    P(["recall_ns=[]"], "recall_ns", id="recall_ns-empty"),
    P(["device=tpu"], "device", id="device-tpu"),
    P(["search=foo"], "search", id="search-foo"),
    P(["on_error=maybe"], "on_error", id="on_error-maybe"),
    P(["split=train2"], "split=train2", id="split-unknown"),
    P(["data=pitts30k", "data.root={pitts:no_positives}"], "pitts30k_test.mat", id="no-query-has-a-positive"),
    P(["data=pitts30k", "data.root={pitts:renamed}"], "utmQ", id="pitts-field-renamed"),
    P(["data=tokyo247", "data.root={tmp}/nowhere"], "tokyo247.mat", id="tokyo-root-missing"),
]

EXPORT_CASES = [
    P(["format=tflite"], "format", id="format-tflite"),
    P(["ckpt_path={ckpt:pretrain}"], "pretraining checkpoint", id="ckpt-pretrain-kind"),
    P(["ckpt_path={ckpt:garbage}"], "garbage.ckpt", id="ckpt-garbage"),
    P(["output={file}/model.onnx"], "is a file", id="output-parent-is-file"),
    P(["image_size=[8,8]"], "image_size", id="image_size-8x8"),
    P(["opset=abc"], "opset", id="opset-abc"),
]

COMPLEXITY_CASES = [
    P(["only=[foo]"], "foo", id="only-unknown"),
    P(["only=[]"], "empty selection", id="only-empty"),
    P(["input_size=[8,8]"], "input_size", id="input_size-8x8"),
    P(["output={file}/c.json"], "is a file", id="output-parent-is-file"),
]

SYNTHETIC_CASES = [
    P(["root={tmp}/city", "preset=huge"], "huge", id="preset-unknown"),
    P(["root={tmp}/city", "preset=tiny", "+no_such_knob=1"], "no_such_knob", id="knob-unknown"),
]


def _fill(args: list[str], tmp: Path, ckpts: dict, pitts: dict) -> list[str]:
    (tmp / "afile").write_text("x")
    (tmp / "adir.json").mkdir(exist_ok=True)

    def sub(a: str) -> str:
        a = a.replace("{tmp}", str(tmp)).replace("{file}", str(tmp / "afile"))
        a = re.sub(r"\{ckpt:(\w+)\}", lambda m: str(ckpts[m.group(1)]), a)
        return re.sub(r"\{pitts:(\w+)\}", lambda m: str(pitts[m.group(1)]), a)

    return [sub(a) for a in args]


def _train_base(tiny_city: Path) -> list[str]:
    return ["data.preset=tiny", f"data.root={tiny_city}", "callbacks.rich_progress_bar=null",
            "callbacks.model_summary=null", "logger=csv", "task.image_size=[48,64]",
            "task.netvlad_init.num_descriptors=2000", "task.netvlad_init.num_images=40", "trainer.max_epochs=1"]


@pytest.mark.parametrize("args,expect", TRAIN_CASES)
def test_train(args, expect, tmp_path, tiny_city, ckpts, pitts, capsys):
    base = _train_base(tiny_city)
    if any(a.startswith("data=") for a in args):
        base = [b for b in base if not b.startswith("data.")]
    if "task=pretrain" in args:
        base = [b for b in base if not b.startswith("task.")]
    code, err = run_cli("src.train", base + _fill(args, tmp_path, ckpts, pitts), tmp_path, capsys)
    assert_one_line_error(code, err, expect)
    # a failed run leaves no run folder with only .hydra in it
    leftovers = [p for p in (tmp_path / "logs").rglob(".hydra")] if (tmp_path / "logs").exists() else []
    assert not leftovers, leftovers


@pytest.mark.parametrize("args,expect", EVAL_CASES)
def test_evaluate(args, expect, tmp_path, tiny_city, ckpts, pitts, capsys):
    base = [f"ckpt_path={ckpts['finetune']}", "data.preset=tiny", f"data.root={tiny_city}", "image_size=[48,64]",
            "log_tensorboard=false"]
    if any(a.startswith("data=") for a in args):
        base = [b for b in base if not b.startswith("data.")]
    given = {a.split("=", 1)[0] for a in args}
    base = [b for b in base if b.split("=", 1)[0] not in given]
    code, err = run_cli("src.evaluate", base + _fill(args, tmp_path, ckpts, pitts), tmp_path, capsys)
    assert_one_line_error(code, err, expect)


@pytest.mark.parametrize("args,expect", EXPORT_CASES)
def test_export(args, expect, tmp_path, ckpts, pitts, capsys):
    base = [f"ckpt_path={ckpts['finetune']}", f"output={tmp_path}/m.onnx"]
    given = {a.split("=", 1)[0] for a in args}
    base = [b for b in base if b.split("=", 1)[0] not in given]
    code, err = run_cli("src.export", base + _fill(args, tmp_path, ckpts, pitts), tmp_path, capsys)
    assert_one_line_error(code, err, expect)


@pytest.mark.parametrize("args,expect", COMPLEXITY_CASES)
def test_complexity(args, expect, tmp_path, ckpts, pitts, capsys):
    code, err = run_cli("src.complexity", _fill(args, tmp_path, ckpts, pitts), tmp_path, capsys)
    assert_one_line_error(code, err, expect)


@pytest.mark.parametrize("args,expect", SYNTHETIC_CASES)
def test_synthetic_city(args, expect, tmp_path, ckpts, pitts, capsys):
    code, err = run_cli("src.data.synthetic", _fill(args, tmp_path, ckpts, pitts), tmp_path, capsys)
    assert_one_line_error(code, err, expect)


def test_catalogue_size():
    """The issue asks for at least 60 cases across the entry points (IMU: test_imu_inputs.py)."""
    n = len(TRAIN_CASES) + len(EVAL_CASES) + len(EXPORT_CASES) + len(COMPLEXITY_CASES) + len(SYNTHETIC_CASES)
    assert n >= 60, n
