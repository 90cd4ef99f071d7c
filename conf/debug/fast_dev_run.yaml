# @package _global_
# One training batch, one validation and one test batch; no checkpoints or loggers.
task_name: debug
trainer:
  fast_dev_run: true
  max_epochs: 1
task:
  netvlad_init:
    num_descriptors: 2000
    num_images: 20
    cache: false
