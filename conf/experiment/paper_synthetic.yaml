# @package _global_
# The paper's pipeline in the same shape on the embedded city (no download needed): scene
# classification pretraining on the city's Places365-layout scene set, then triplet fine-tuning
# and Recall@N on its test split. Learning rates are raised from the paper's (which assume
# ImageNet/Places365-scale pretraining) so that a from-scratch CPU run learns in minutes.
#   python -m src.train experiment=paper_synthetic
#   python -m src.train -m experiment=paper_synthetic backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc
defaults:
  - override /data: synthetic
task_name: paper_synthetic
tags: [paper, synthetic]
pretrain_stage:
  data_config: null
  task:
    image_size: [64, 64]
    datamodule: {batch_size: 64}
  trainer:
    max_epochs: 15
task:
  module:
    optimizer: {lr: 0.01}
trainer:
  max_epochs: 10
