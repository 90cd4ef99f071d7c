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
  - pretrain_stage: none      # optional scene-classification stage first: scenes | places365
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
# per-image colour normalisation carried by the fine-tuned model and saved in its checkpoint, so that
# src.evaluate / src.retrieve / src.localize apply it too; the pretraining (pretrain_stage, task=pretrain)
# applies it before the backbone as well (src.data.augment.InstanceColourNorm options;
# {} = its defaults: each channel to a daytime view's mean/std; null = none)
input_norm: null
# pretrain_stage (a config group, conf/pretrain_stage/): the paper's scene-classification stage
# before fine-tuning; its best checkpoint becomes backbone.init_from. A stage runs when an option
# is selected (pretrain_stage=none drops it, leftover pretrain_stage.* settings included).
# write metrics.json (final val/test figures and timings) into the run directory
metrics_file: metrics.json

hydra:
  callbacks:
    combine_results:      # a multirun (-m backbone=msgc,vgg16 / ckpt_path=A,B) -> one combined.md of the jobs' metrics.json
      _target_: src.utils.hydra_callbacks.CombineResults
