# @package _global_
# The paper's comparison on the embedded city, the five backbones on equal terms (no download):
# every network starts from random weights, all layers trainable, and gets the same budget in
# steps (not in wall time):
#   * scene-classification pretraining on the city's Places365-layout scene set (22 categories,
#     40 views each: 880 training images), 64x64, batch 64, SGD (conf/task/pretrain.yaml),
#     10 epochs = 140 steps;
#   * triplet fine-tuning at 120x160, batch 4 queries x (1 + 1 + 5 negatives), the demo's Adam 3e-5,
#     2 epochs of the 400 training queries (a third each by day / sunset / night) = 200 steps,
#     the mining cache refreshed at each epoch start, validation after each epoch, best on val R@1;
#   * the model's per-image colour normalisation (input_norm: {}, as in the demo);
#   * then test Recall@N (200 queries) overall and by condition.
# Cost on one core of the 2-core Xeon (benchmarks/bench_train.py-style probe, 1 thread): a
# fine-tuning step 0.28 s (MSGC, AlexNet), 0.6 s (MobileNetV3, GhostNet), 7.5 s (VGG16); VGG16's
# pretraining step 3.6 s and its inference 12.5 img/s at 120x160, so VGG16 is about 3/4 of the sweep
# (the sweep's wall time per job is in each job's metrics.json `timings_s` and in paper_table.md;
# measured 2026-12-16 on one core: 82.5 min, VGG16 56.9, GhostNet 8.7, MobileNetV3 8.9, MSGC 4.3,
# AlexNet 3.7 -- table and figure in the README).
# The condition augmentation and a 10x NetVLAD learning rate (`task.datamodule.augment={}` /
# `task.module.aggregator_lr_mult=10`) lost test R@1 in the demo's probes; see the README.
#   python -m src.train -m experiment=paper_synthetic backbone=msgc,alexnet,mobilenetv3,ghostnet,vgg16
#   python benchmarks/paper_table.py logs/paper_synthetic/multiruns/<timestamp>
# (Hydra's basic launcher runs the jobs in the order given: VGG16, the slowest, last.)
# The city is the `small` preset as it stands (Tokyo-like thirds of day/sunset/night queries in every
# split), generated under its own root data/synthetic/paper_<preset>_seed<seed> so that it does not
# replace the demo's city.
defaults:
  - override /data: synthetic
  - override /pretrain_stage: scenes
task_name: paper_synthetic
tags: [paper, synthetic]
input_norm: {}            # per-image colour normalisation, part of the model (as in the demo)
data:
  preset: small             # the `small` preset (data=synthetic's default is `demo`, the demo's city)
  root: ${city_dir:${paths.data_dir}/synthetic,paper_${.preset},${.seed},${.overrides}}
backbone:
  trainable_from: null        # equal terms: no ImageNet weights, so no layer is frozen (VGG16: conv5 otherwise)
pretrain_stage:
  task:
    image_size: [64, 64]
    datamodule:
      batch_size: 64
  trainer:
    max_epochs: 10
task:
  netvlad_init:
    num_descriptors: 20000
    num_images: 300
  datamodule:
    batch_size: 4
    mining:
      num_negs: 5
    eval_batch_size: 64
  module:
    channels_last: true
    optimizer:
      name: adam
      lr: 3.0e-5
      weight_decay: 0.0
trainer:
  max_epochs: 2
callbacks:
  early_stopping:
    patience: 100
