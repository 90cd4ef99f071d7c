# python -m src.bench [speed=quick] [output=PATH] — CPU images/s of the five NetVLAD models (src/models/speed.py).
defaults:
  - speed: full
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

output: null          # JSON of the records

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
