# @package _global_
# Root config of `python -m src.train`. Compose with overrides, e.g.
#   python -m src.train backbone=vgg16 trainer.max_epochs=3
#   python -m src.train -m backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - backbone: msgc
  - aggregator: netvlad
  - task: finetune
  - trainer: cpu
  - logger: tensorboard
  - callbacks: default
  - experiment: null
  - debug: null

task_name: train
tags: [dev]
seed: 42
# resume: path of a checkpoint written by an earlier run (e.g. .../checkpoints/last.ckpt)
ckpt_path: null
# evaluate the best checkpoint on the test split after fitting (finetune only)
test: true
# also evaluate the test split before training (the demo reports untrained vs trained)
test_before_fit: false
# optional scene-classification pretraining run first (the paper's Places365 stage); its best
# checkpoint becomes backbone.init_from. Keys: data_config (a conf/data option, null = this
# data's own scene set), data / task / trainer (overrides of that stage). See experiment/.
pretrain_stage: null
# write metrics.json (final val/test figures and timings) into the run directory
metrics_file: metrics.json
