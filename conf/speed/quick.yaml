# A short run: 224x224, batch 1, fp32, NCHW and channels_last, 5 rounds of 0.25 s.
defaults:
  - full
  - _self_

sizes: [[224, 224]]
batches: [1]
dtypes: [fp32]
repeats: 5
min_time: 0.25
