# @package _global_
# The paper's whole pipeline on the real data: Places365 scene-classification pretraining of the
# backbone, then Pitts30k triplet fine-tuning (NetVLAD protocol: SGD lr 1e-4, momentum 0.9,
# weight decay 1e-3, StepLR(5, 0.5), margin 0.1 on squared distances, early stopping on R@5),
# then Recall@N on Pitts30k-test. Give the dataset roots:
#   python -m src.train experiment=paper_pitts30k data.root=/data/pitts places365_root=/data/places365
#   python -m src.train -m experiment=paper_pitts30k backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc \
#       data.root=/data/pitts places365_root=/data/places365
# Evaluate on Tokyo 24/7 afterwards with python -m src.evaluate ckpt_path=... data=tokyo247.
defaults:
  - override /data: pitts30k
  - override /trainer: gpu
  - override /pretrain_stage: places365
task_name: paper_pitts30k
tags: [paper, pitts30k]
places365_root: ???
pretrain_stage:
  data:
    root: ${places365_root}
    scenes:
      layout: auto
  task:
    image_size: [224, 224]
    datamodule: {batch_size: 128, num_workers: 8}
  trainer:
    max_epochs: 30
task:
  image_size: [480, 640]
  netvlad_init: {num_descriptors: 50000, num_images: 500}
  datamodule: {batch_size: 4, eval_batch_size: 24, num_workers: 8}
  module:
    loader_threads: 8
    optimizer: {lr: 1.0e-4}
trainer:
  max_epochs: 30
callbacks:
  early_stopping:
    patience: 10
