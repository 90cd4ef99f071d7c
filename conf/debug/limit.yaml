# @package _global_
# A short run on a fraction of the data (smoke test of the whole loop incl. checkpoints).
task_name: debug
trainer:
  max_epochs: 2
  limit_train_batches: 3
  limit_val_batches: 1.0
  limit_test_batches: 1.0
