# @package _global_
# The `make demo` run: MSGC-NetVLAD trained (scene pretraining + triplet fine-tuning) on the embedded `small` city on CPU,
# test-split Recall@N reported before and after training.
defaults:
  - override /data: synthetic
  - override /backbone: msgc
  - override /trainer: cpu
  - override /pretrain_stage: scenes
task_name: demo
tags: [demo, synthetic, msgc]
test_before_fit: true
# per-image colour normalisation in the model (night/sunset queries reach the network with daytime
# channel statistics): test R@1 32.0 -> 44.8, sunset 3.3 -> 15.3, night 4.0 -> 12.0 (issue 14 probes)
input_norm: {}
# the paper's two stages: scene-classification pretraining on the city's Places365-layout scene
# set, then triplet fine-tuning (the "untrained" row is the randomly initialised network)
pretrain_stage:
  task:
    image_size: [64, 64]
    datamodule: {batch_size: 64}
  trainer:
    max_epochs: 30
data:
  # the `demo` preset (src/data/synthetic/config.py): the `small` city with Pitts30k-like queries (70/15/15
  # day/sunset/night, from the street, occluders, exposure jitter, 5 % repeated facades), a scene set of
  # 100 views per category, 400 val / 1,000 test queries; also the default city of data=synthetic and
  # src.localize, so the README's commands run on the city the demo trained for
  preset: demo
trainer:
  max_epochs: 2
  log_every_n_steps: 5
task:
  netvlad_init:
    num_descriptors: 20000
    num_images: 300
  # fine-tuning: the gentle recipe (Adam 3e-5, one lr, StepLR, no augmentation). A recipe chosen on val
  # R@1 in the issue-14 probes (Adam 1e-4, NetVLAD x10, cosine with warm-up, query-only condition
  # augmentation; val 44.0 -> 46.8, within the +-2.5 s.d.) gave test 44.7 -> 47.2 in one full demo and
  # 45.8 -> 40.8 in the next (fresh clone, 2026-12-16): not reproducible, so not adopted (README,
  # "Triplet fine-tuning, third session"). Its pieces stay available as overrides.
  datamodule:
    batch_size: 4
    mining:
      num_negs: 5
    eval_batch_size: 64
  module:
    optimizer:          # gentle fine-tuning of the pretrained backbone (Adam; SGD needs far more steps)
      name: adam
      lr: 3.0e-5
      weight_decay: 0.0
    scheduler:
      step_size: 3
      gamma: 0.5
callbacks:
  early_stopping:
    patience: 100
