# @package _global_
# Root config of `python -m src.evaluate ckpt_path=... data=pitts30k|tokyo247|synthetic`.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic

task_name: eval
seed: 42
ckpt_path: ???
split: test
# optional JSON output path (else <run dir>/results.json); a markdown table is written next to it
output: null
image_size: [120, 160]      # (H, W) database and query images are resized to; null keeps native size
query_resize: null          # Tokyo 24/7: (H, W) for the large phone queries; null = image_size
batch_size: 32
num_workers: 0
device: auto                # auto | cpu | cuda
recall_ns: [1, 5, 10, 20, 25]
# PCA-whitening fitted on the training database descriptors (null = off)
pca_dim: null
search: auto                # exact search backend: auto (blocked torch) | torch | numpy | faiss
on_error: raise             # corrupt image: raise | skip
log_tensorboard: true

hydra:
  callbacks:
    combine_results:      # a multirun (-m ckpt_path=A,B) -> one combined.md of the jobs' results.json
      _target_: src.utils.hydra_callbacks.CombineResults
