# @package _global_
# Semi-real fusion ablation: `python -m src.fusion recording=PATH [p=0.7 seeds=20 output=DIR]`
# Real IMU walk (PDR with and without MDR) + simulated VPR candidate lists at every other
# ground-truth point, scored at the held-out points (75th-percentile error, mean ± std over seeds).
defaults:
  - _self_
  - paths: default
  - hydra: default
  - fusion: default

task_name: localize
recording: ???            # IMU recording with ground-truth points, e.g. ../shared/data/imu/ipin2023
p: 0.7                    # probability that the rank-1 candidate is the right place
seeds: 20                 # seeds 0..seeds-1 of the candidate simulation
ps: [0.5, 0.7, 0.9]       # rank-1 probabilities of the sweep table
output: null              # folder for ablation.json / error_cdf.png / trajectories.png (null: run dir)
plots: true
compare_white: true       # also run top1 / GES with the paper's white-noise error accumulation
pdr: {}                   # overrides of src.pdr.pipeline.PDRConfig fields (use_mdr is set per method)
sim:
  _target_: src.fusion.ablation.SimConfig
  p: ${p}
  k: 25
  obs_every: 2            # every other ground-truth point gets an observation, the rest are scored
  obs_offset: 0
  true_noise: 1.0         # right place: truth + N(0, 1 m^2) (offset of the nearest reference image)
  near_miss_frac: 0.3     # lower ranks: near misses 1.5..5 m from the truth
  near_miss_min: 1.5
  near_miss_max: 5.0
  confusable_frac: 0.5    # wrong candidates: other ground-truth points (confusable places) or random far
  far_min: 10.0
  area_margin: 20.0
  true_in_list: 0.8       # rank 1 wrong: right place at rank 2..true_rank_max with this probability
  true_rank_max: 5
  wrong_cluster_frac: 0.3 # rank 1 wrong: lower ranks that are further images of that wrong place
