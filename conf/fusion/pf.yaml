# Particle filter over [x, y, heading offset, scale] with a mixture likelihood over the top-25
# candidates (rank-weighted + outlier component), filterpy systematic resampling -> src.fusion.particle
defaults:
  - default
  - _self_
# (src.fusion.kalman.pf_config; heading_rw and outlier_prob chosen on the training routes Trial01-04)
filter: pf
heading_rw: 0.05       # wider than the EKF's: keeps the particle cloud diverse
heading_std0: 0.2      # the particle filter keeps the wider start spread it was chosen with (Trial01-04)
scale_std0: 0.05
scale_rw: 0.01
particles: 1000
outlier_prob: 0.1
obs_std: 1.5           # the particle filter keeps the fix std it was chosen with (the default's is 2.5): the
                       # semi-real ablations' PF row keeps it under fix_std=auto / null whichever fusion= is
                       # composed, fix_std=<m> sets it (src.localization.semireal._pf_row); a walk run with
                       # fusion=pf (python -m src.localize walk...) takes fix_std as every extended filter
