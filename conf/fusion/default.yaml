# Fusion of PDR steps with VPR candidates (paper 2.4, Algorithm 1) -> src.fusion.kalman.FusionConfig
_target_: src.fusion.kalman.FusionConfig
mode: ges              # ges | top1 | voted | none
heading_error: bias    # bias (default: heading error correlated since the last fix) | white (paper: independent per step)
gamma: 2.5             # GES margin: half the spacing of adjacent beacons (IPIN POSI points: gamma_from_beacons = 2.50 m)
sigma_l_frac: 0.15     # step-length std = 15 % of the step length
obs_std: 1.0           # visual fix std (m): R = obs_std^2 I
init_std: 0.5          # start position std (m): P0 = init_std^2 I
smoothing: 0.8         # low-pass a in x = a x + (1 - a) x_{i-1} at update steps (1 = off)
smooth_every_step: false
top_k: 25
voting: {}             # kwargs of src.retrieval.voting.reference_position (radius, mode) for mode=voted
