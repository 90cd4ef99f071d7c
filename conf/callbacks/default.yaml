# ModelCheckpoint on the task's monitored metric (finetune: val/R@1), last.ckpt (the last state:
# every epoch end and every N steps, src.training.checkpointing), early stopping (finetune: on
# val/R@5), learning-rate monitor and a Rich progress bar. The best checkpoint holds the weights
# (and hyper-parameters) only, for evaluation and deployment; resuming reads last.ckpt, which
# also holds the optimiser, loops and random generators. VGG16: 59 MB instead of 177 MB.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: ${task.monitor}
  mode: max
  save_last: false              # Lightning's last.ckpt follows the best one; see last_checkpoint
  save_top_k: 1
  save_weights_only: true
  auto_insert_metric_name: false
last_checkpoint:
  _target_: src.training.checkpointing.LastCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  every_n_train_steps: 100      # also every N optimiser steps (0: epoch ends only)
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: ${oc.select:task.early_stopping_monitor,${task.monitor}}
  mode: max
  patience: 10
  min_delta: 0.0
  check_on_train_epoch_end: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
rich_progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
model_summary:
  _target_: lightning.pytorch.callbacks.RichModelSummary
  max_depth: 1
