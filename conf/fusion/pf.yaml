# Particle filter over [x, y, heading offset, scale] with a mixture likelihood over the top-25
# candidates (rank-weighted + outlier component), filterpy systematic resampling -> src.fusion.particle
defaults:
  - default
  - _self_
filter: pf
particles: 1000
outlier_prob: 0.2
