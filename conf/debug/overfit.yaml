# @package _global_
# Overfit a handful of training queries (sanity check that the loss can go to zero).
# Lightning's overfit_batches also limits validation to that many batches (limit_val_batches cannot
# widen it), and those hold only database images: no val/R@N is logged. So early stopping and the
# best checkpoint on the monitored val/R@N are off; last.ckpt is kept and the test at the end
# scores the final weights. Watch train/loss fall.
# For task=finetune (max_train_queries caps its training queries); task=pretrain's data module has no
# such option: add ~task.datamodule.max_train_queries there.
task_name: debug
trainer:
  max_epochs: 20
  overfit_batches: 3
  num_sanity_val_steps: 0
task:
  datamodule:
    max_train_queries: 12
callbacks:
  early_stopping: null
  model_checkpoint: null
