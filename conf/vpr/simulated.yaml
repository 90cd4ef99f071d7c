# The semi-real ablation's candidate simulator (src.localization.semireal.SimConfig) at the beacons;
# beacons without database coverage never get the right place -> SimulatedVPR
kind: simulated
sim:
  p: 0.7
  k: 25
  true_noise: 1.0
  near_miss_frac: 0.3
  near_miss_min: 1.5
  near_miss_max: 5.0
  confusable_frac: 0.5
  far_min: 10.0
  area_margin: 20.0
  true_in_list: 0.8
  true_rank_max: 5
  wrong_cluster_frac: 0.3
