# Scene-classification pretraining (Places365 or the embedded city's scene set).
# The checkpoint feeds fine-tuning through backbone.init_from=<ckpt>.
name: pretrain
image_size: [128, 128]
datamodule:
  _target_: src.data.datamodules.ClassificationDataModule
  _partial_: true
  _convert_: all
  image_size: ${..image_size}
  batch_size: 64
  num_workers: 0
  augment: null                 # condition augmentation (src.data.augment options) after the random crop, flip and colour jitter; null = none
module:
  _target_: src.training.pretrain_module.PretrainModule
  _partial_: true
  _convert_: all
  label_smoothing: 0.1
  dropout: 0.2
  optimizer:
    _target_: src.training.optim.make_optimizer
    _partial_: true
    name: sgd
    lr: 0.05
    momentum: 0.9
    weight_decay: 1.0e-4
    nesterov: true
  scheduler:
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_epochs}
monitor: val/top1
