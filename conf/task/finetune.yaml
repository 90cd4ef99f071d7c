# Triplet fine-tuning under the NetVLAD protocol (paper eq. 7: margin 0.1 on squared distances).
name: finetune
image_size: [120, 160]          # (H, W); Pitts30k cutouts are 480x640 (4:3)
netvlad_init:                   # vladv1 k-means initialisation (skipped when resuming)
  enabled: true
  num_descriptors: 50000
  num_images: 500
  cache: true                   # cached per backbone weights, dataset and settings under paths.cache_dir
datamodule:
  _target_: src.data.datamodules.VPRDataModule
  _partial_: true
  _convert_: all
  image_size: ${..image_size}
  batch_size: 4                 # queries per step (each with 1 positive + up to 10 negatives)
  eval_batch_size: 32
  num_workers: 0
  on_error_train: skip          # corrupt training image: skip and count
  on_error_eval: raise          # corrupt evaluation image: fatal
  max_train_queries: null
  augment: null                 # triplet-image augmentation (src.data.augment.make_train_transform options; null = none)
  augment_target: all           # augmented triplet images: all | queries (database kept as captured)
  colour_norm: null             # removed (setting it is an error): use the model's input_norm (conf/train.yaml), which every reader applies
  seed: ${seed}
  mining:                       # the radii default to the training split's own (null); set them to override
    pos_thr: null               # training positives within sqrt(nonTrivPosDistSqThr) m (10 m in Pitts30k/250k, TokyoTM, the city)
    neg_thr: null               # negatives beyond posDistThr m (25 m in the same sets)
    num_neg_samples: 1000
    num_negs: 10
    neg_cache_size: 10
    margin: ${...module.loss.margin}
module:
  _target_: src.training.finetune_module.FinetuneModule
  _partial_: true
  _convert_: all
  loss:                         # eq. 7 of the paper: triplet ranking loss on squared distances
    _target_: src.training.losses.triplet_margin_sq
    _partial_: true
    margin: 0.1
  refresh_every: 1000           # queries between mining-cache refreshes
  loader_threads: 2
  recall_ns: [1, 5, 10, 20, 25]
  log_images: true
  channels_last: true           # images and weights in channels_last (benchmarks/bench_train.py: 1.1-2.3x per step on CPU)
  bn_mode: recalibrate         # BatchNorm on running statistics, re-estimated at each cache refresh (or: train)
  bn_images: 256
  bn_query_frac: 0.5            # share of training queries among the recalibration images (rest: database)
  aggregator_lr_mult: 1.0       # NetVLAD learning rate = optimizer.lr x this (separate parameter group)
  optimizer:                    # the NetVLAD protocol: SGD lr 1e-4, momentum 0.9, weight decay 1e-3
    _target_: src.training.optim.make_optimizer
    _partial_: true
    name: sgd                   # sgd | adam | adamw
    lr: 1.0e-4
    momentum: 0.9
    weight_decay: 1.0e-3
  scheduler:
    _target_: torch.optim.lr_scheduler.StepLR
    _partial_: true
    step_size: 5
    gamma: 0.5
monitor: val/R@1
early_stopping_monitor: val/R@5
