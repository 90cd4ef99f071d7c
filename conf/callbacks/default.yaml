# ModelCheckpoint on the task's monitored metric (finetune: val/R@1) plus last.ckpt,
# early stopping (finetune: on val/R@5), learning-rate monitor and a Rich progress bar.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: ${task.monitor}
  mode: max
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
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
