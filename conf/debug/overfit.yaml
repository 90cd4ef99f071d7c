# @package _global_
# Overfit a handful of training queries (sanity check that the loss can go to zero).
task_name: debug
trainer:
  max_epochs: 20
  overfit_batches: 3
task:
  datamodule:
    max_train_queries: 12
