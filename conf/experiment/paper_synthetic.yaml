# @package _global_
# The paper's comparison on the embedded city, the five backbones on equal terms (no download):
# every network starts from random weights, all layers trainable, and gets the same budget --
# scene-classification pretraining on the city's Places365-layout scene set (64x64, batch 64,
# `pretrain_stage.trainer.max_epochs` epochs), then triplet fine-tuning
# (120x160, batch 4 queries x (1 + 1 + 5 negatives), the demo's Adam 3e-5, `trainer.max_epochs`
# epochs of the training queries), then test Recall@N overall and by condition. Then the table in
# the paper's layout and the figure (the condition augmentation and a 10x NetVLAD learning rate,
# `task.datamodule.augment={}` / `task.module.aggregator_lr_mult=10`, lost test R@1 in the demo's
# probes; see the README):
#   python -m src.train -m experiment=paper_synthetic backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc
#   python benchmarks/paper_table.py logs/paper_synthetic/multiruns/<timestamp>
# The city is the `small` preset as it stands (Tokyo-like thirds of day/sunset/night queries in every
# split), generated under its own root data/synthetic/paper_<preset>_seed<seed> so that it does not
# replace the demo's city.
defaults:
  - override /data: synthetic
  - override /pretrain_stage: scenes
task_name: paper_synthetic
tags: [paper, synthetic]
data:
  root: ${paths.data_dir}/synthetic/paper_${.preset}_seed${.seed}
backbone:
  trainable_from: null        # equal terms: no ImageNet weights, so no layer is frozen (VGG16: conv5 otherwise)
pretrain_stage:
  task:
    image_size: [64, 64]
    datamodule:
      batch_size: 64
  trainer:
    max_epochs: 15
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
