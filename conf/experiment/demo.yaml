# @package _global_
# The `make demo` run: MSGC-NetVLAD trained from scratch on the embedded `small` city on CPU,
# test-split Recall@N reported before and after training.
defaults:
  - override /data: synthetic
  - override /backbone: msgc
  - override /trainer: cpu
task_name: demo
tags: [demo, synthetic, msgc]
test_before_fit: true
data:
  preset: small
trainer:
  max_epochs: 6
  log_every_n_steps: 5
task:
  netvlad_init:
    num_descriptors: 20000
    num_images: 300
  datamodule:
    batch_size: 4
    eval_batch_size: 64
  module:
    optimizer:
      lr: 0.01
    scheduler:
      step_size: 3
      gamma: 0.5
callbacks:
  early_stopping:
    patience: 100
