# Default fusion (issue 11, F4): a bank of two extended Kalman filters over [x, y, heading offset, step-length
# scale] (src.fusion.ekf), one on the MDR-PDR and one on the PDR without MDR (both have the same step times,
# src.pdr.pipeline.run_pdr_pair; each filter uses its own track's lengths and headings), reporting the one the fixes
# make more probable (src.fusion.imm, filter: imm);
# candidate clusters gated by a chi-square innovation test -> src.fusion.kalman.FusionConfig
# fusion=paper: the paper's position-only KF + GES; fusion=pf: particle filter over the same state.
# Parameters (F3): heading_std0, heading_rw, scale_std0, scale_rw, gate_prob, min_support and confirm_support chosen
# jointly on the IPIN 2023 training routes Trial01-04 (both repetitions; semi-real ablation, p = 0.3-0.9, 10 seeds)
# and on simulated city walks seeds 10-12 with the real MSGC retrievals of /tmp/L_msgc_ep1.ckpt; reported on
# Trials 22, 23, 26, 27 and walk seeds 0-2 (README, fusion). sigma_l_frac and the per-step yaw variance are the PDR's own.
# F4: filter imm, imm_output map and obs_std 2.5 chosen on the same training side (Trials 01-04, 10 seeds; walk seeds
# 10-12 with the demo checkpoint's real retrievals): the largest obs_std that keeps the training logs' p = 0.7 ratio
# <= 0.6 (1.5: 2.91 m / walks 14.4 m; 2.5: 2.96 / 8.0; 3.0: 3.07 / 7.6; measured at F4, commit 067b159). On today's
# code (after the session-16 two-fix confirmation fix) 2.5 gives 3.04 m, a ratio of 0.601, at the rule's edge; the
# shipped runs do not use it: fix_std: auto (conf/localize.yaml) sets obs_std from the VPR source (F5), and the
# semi-real ablation then runs at the simulator's 1 m (training side 2.92 m, 0.58x). 2.5 is the value for a source
# whose error is unknown (fix_std=null, a real walk with photos).
_target_: src.fusion.kalman.FusionConfig
filter: imm            # imm (two-track EKF bank, needs both PDR tracks) | ekf (one track) | pf | kf (the paper's filter, fusion=paper)
mode: ges              # ges (gated) | top1 | voted | none
gate: chi2             # chi2: Mahalanobis distance of each candidate cluster vs chi-square(2) | paper: T = sqrt(trace P) + gamma
gate_prob: 0.999       # chi-square gate probability (d^2 < 13.8)
cluster_radius: 8.0    # candidates within 8 m of a better-ranked one are scored together (0 = rank order only)
heading_std0: 0.1      # start std of the heading offset (rad); null = the PDR's own yaw std at the first step
heading_rw: 0.02       # heading-offset random walk (rad per sqrt(m) walked)
scale_std0: 0.02       # start std of the step-length scale
scale_rw: 0.004        # step-length scale random walk (per sqrt(m))
# Robust acceptance against real retrievals (wrong candidates that agree on a confusable place). Chosen on
# simulated city walks seeds 10-12 with the MSGC checkpoint /tmp/L_msgc_ep1.ckpt (R@1 ~27 %) and the oracle /
# simulated lists (reported on seeds 0-2, README end-to-end); see src.fusion.ekf.
select: likelihood     # among the gated clusters: rank weight x innovation likelihood | rank (the paper's: best-ranked in the gate)
max_gate_m: 15.0       # an accepted cluster lies within 15 m + gate_growth x (m walked since the last fix) of the prediction
gate_growth: 0.05      # ... the PDR's error growth (5 % of the distance walked; MDR-PDR p75 ~ 2 % of 1.5 km)
min_support: 0.0       # share of the list's rank weight an unconfirmed cluster needs (0: any gated cluster; real lists
                       # often hold the right place once, at rank 5-20, so a support share rejected the right fixes)
heading_max: 0.35      # |heading offset| <= 0.35 rad (20 deg) after any update
scale_max: 0.15        # |step scale - 1| <= 0.15 after any update
confirm_above_m: 0.0   # two-fix consistency always on: unconfirmed fixes update the position only
confirm_support: 0.0   # share a confirmed cluster needs (two beacons agreeing is the evidence)
confirm_tol_m: 5.0     # a fix is confirmed when its offset from a gated cluster of the previous beacon matches the PDR displacement within 5 m
smoother: none         # none (causal) | rts (offline Rauch-Tung-Striebel, batch fuse() only)
heading_error: bias    # (kf) bias | white, see fusion=paper
gamma: 2.5             # half the spacing of adjacent beacons (gate=paper / kf); IPIN POSI points: 2.50 m
sigma_l_frac: 0.15     # white step-length std = 15 % of the step length (the paper's)
obs_std: 2.5           # std of one right visual fix (m); a cluster adds its spread (F3: 1.5; real fixes lie 3-8 m off)
                       # python -m src.localize / the demo set it from the VPR source (fix_std: auto, conf/localize.yaml;
                       # src.localization.fix_noise): the checkpoint's validation right-fix error, the simulator's noise
obs_adapt: 0.0         # (ekf / imm) EMA weight of the innovation-adapted fix variance per accepted fix (0 = fixed obs_std)
obs_adapt_max: 10.0    # ... never above this std (m)
imm_output: map        # (imm) map: the more probable filter's estimate | mean: the probability-weighted mixture
imm_switch: 0.05       # (imm) Markov switching probability before each list (keeps either track recoverable)
imm_outlier: 0.1       # (imm) outlier weight of a list's likelihood (a list far from both tracks tells nothing)
imm_clutter_area: 2500.0  # (imm) the outlier component's uniform density is 1 / this (m^2)
imm_prior: 0.5         # (imm) start probability of the first track (the fused base, MDR-PDR)
init_std: 0.5          # start position std (m)
smoothing: 1.0         # low-pass a in x = a x + (1 - a) x_{i-1} at update steps (1 = off)
smooth_every_step: false
top_k: 25
voting: {}             # kwargs of src.retrieval.voting.reference_position (radius, mode) for mode=voted
particles: 1000        # (pf)
outlier_prob: 0.1      # (pf) weight of the outlier component of the mixture likelihood
seed: 0                # (pf)
