# @package _global_
# The `make demo` run: MSGC-NetVLAD trained (scene pretraining + triplet fine-tuning) on the embedded `small` city on CPU,
# test-split Recall@N reported before and after training.
defaults:
  - override /data: synthetic
  - override /backbone: msgc
  - override /trainer: cpu
task_name: demo
tags: [demo, synthetic, msgc]
test_before_fit: true
# the paper's two stages: scene-classification pretraining on the city's Places365-layout scene
# set, then triplet fine-tuning (the "untrained" row is the randomly initialised network)
pretrain_stage:
  data_config: null
  task:
    image_size: [64, 64]
    datamodule: {batch_size: 64}
  trainer:
    max_epochs: 45
data:
  preset: small
  # Pitts30k-like: mostly daytime queries (Tokyo-like night/sunset stays a third of the default mix)
  overrides:
    condition_mix: {day: 0.7, sunset: 0.15, night: 0.15}
    occluder_rate: 0.2
    exposure_jitter: 0.2
    repeat_frac: 0.05
trainer:
  max_epochs: 2
  log_every_n_steps: 5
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
