# python -m src.complexity [output=PATH] [only=[msgc]] — paper Table 1 (FLOPS/params) + real totals.
defaults:
  - backbone@models.vgg16: vgg16
  - backbone@models.alexnet: alexnet
  - backbone@models.mobilenetv3: mobilenetv3
  - backbone@models.ghostnet: ghostnet
  - backbone@models.msgc: msgc
  - aggregator: netvlad
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

input_size: [224, 224]
output: null          # JSON path
only: null            # subset of model names, e.g. [msgc,mobilenetv3]
num_threads: 2

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
