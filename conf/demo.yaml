# @package _global_
# Root config of `python -m src.demo` (= `make demo`): the training config with experiment=demo.
defaults:
  - train
  - override experiment: demo
  - _self_
