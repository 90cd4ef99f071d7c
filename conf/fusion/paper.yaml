# The paper's fusion (section 2.4, Algorithm 1): position-only Kalman filter (A = H = I) + GES
# threshold T = sqrt(sigma_p^2) + gamma, low-pass smoothing at updates -> src.fusion.kalman.paper_config
defaults:
  - default
  - _self_
filter: kf
mode: ges              # ges | top1 | voted | none
gate: paper
heading_error: bias    # bias (heading error correlated since the last fix) | white (the paper's literal formula)
gamma: 2.5
sigma_l_frac: 0.15
obs_std: 1.0
init_std: 0.5
smoothing: 0.8         # low-pass a in x = a x + (1 - a) x_{i-1} at update steps (1 = off)
