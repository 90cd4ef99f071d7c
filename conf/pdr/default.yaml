# MDR-PDR parameters -> src.pdr.config.PDRConfig (see its docstring for where each default comes from)
_target_: src.pdr.config.PDRConfig
# Which files chose what: step detection -- Oxford step counts + IPIN trial 01 step regularity;
# weinberg_k and beta -- the IPIN trial-01 calibration, confirmed as the all-logs choice of
# `python -m src.pdr.crossval grid=steps` on ipin2023/more/; MDR -- `nested=true` (below).
# Reported, never used to choose anything: aymdi-loop, xio, ILC 2.0 (the oxford counts chose the step
# threshold); ipin2023/more/ heading figures are nested leave-one-route-out.
# step detection: sliding mean of |a| (window N), peaks > T_peak at least T_time apart and above
# g + rho (mean recent peak - g), rho = step_rel_threshold = 0.4: the largest of 0.3/0.4/0.5/0.7 that
# keeps the simulated city walks' step counts (gait amplitude varies step to step; 0.5 drops 4 % on
# seed 3) and the aymdi/Oxford counts (0.7: Oxford front pocket -3 %); the ILC files never chose it
step_window_s: 0.15
peak_threshold: 10.4        # m/s^2
min_step_interval_s: 0.35
max_stride_s: 1.5
step_rel_threshold: 0.4     # adaptive peak threshold rho (0 = off)
step_peak_avg_steps: 4.0
# Weinberg step length L = K (a_max - a_min)^(1/4); K calibrated on the IPIN 2023 walk
weinberg_k: 0.45
vertical: auto              # auto | attitude | magnitude
step_length_rel_std: 0.15
# attitude filter (Madgwick; IMU-only in the kf/qsf/xio/magdip modes, MARG in band/paper)
beta: 0.05
beta_init: 1.0
init_s: 1.0
forward_axis: [0.0, 1.0, 0.0]
# magnetic disturbance rejection. The MDR defaults below are the choice of the nested procedure of
# python -m src.pdr.crossval nested=true (strategy by leave-one-route-out, then its parameters; fixed
# grid GRIDS["nested_mdr"]) run on all fifteen IPIN 2023 logs of ../shared/data/imu/ipin2023/more/
# (absolute heading, declination +4.0 deg). Reported figures for those logs are the nested
# cross-validated ones (mean p75 at the points after the start 4.42 m, PDR without MDR 3.84 m: on unseen
# routes the MDR does not pay; session 23); aymdi-loop, oxford, xio and ILC were never used to choose the MDR. Presets: pdr=band (previous default), pdr=paper, pdr=no_mdr,
# pdr=madgwick_no_mdr.
use_mdr: true
mdr_mode: kf                # kf | qsf | xio | magdip ('+'-joined, offset filter) | band | paper (Madgwick MARG)
mdr_window_s: 1.0
mdr_t_m: 5.0                # uT
mdr_t_i_deg: 10.0
mdr_hold_s: 0.0
mdr_paper_t_m: null
mdr_paper_t_i_deg: null
mdr_ref: static             # static | window | given
mdr_m_ref: null
mdr_i_ref_deg: null
mdr_ref_window_s: 2.0
mdr_ref_t0: null            # window start, s of recording time (null = first sample; outside the recording: error)
mdr_ref_search_s: 60.0
mdr_static_gyr: 0.25
mdr_qsf_deg: 5.0            # qsf: hard test on the field-direction change over mdr_qsf_window_s
mdr_qsf_window_s: 0.5
mdr_xio_deg: 10.0           # xio: |magnetometer yaw - filter yaw| threshold
mdr_recover_s: 0.0          # recovery trigger / coasting bound, s (0 = off)
mdr_ref_tau_s: 0.0          # adaptive magnitude/dip reference time constant, s (0 = fixed)
mdr_offset_tau_s: 2.0       # offset-filter time constant without kf
mdr_rate_tau_s: 0.0         # drift-rate loop without kf (0 = off)
mdr_max_rate_dps: 1.0
mdr_kf_drift_dps: 0.3       # kf: heading variance growth, deg/sqrt(s) (grows while coasting)
mdr_kf_mag_std_deg: 5.0     # kf: base magnetometer heading std per sample
mdr_kf_deg_per_ut: 10.0     # kf: + this many deg of std per uT of |m| - m_ref
mdr_kf_deg_per_dip_deg: 0.0 # kf: + per deg of inclination change
mdr_kf_qsf_gain: 1.0        # kf: + per deg of field-direction change over mdr_qsf_window_s
mdr_kf_gate: 0.0            # kf: innovation gate in sigmas (0 = off)
mdr_kf_rate_rw_dps: 0.0     # kf: drift-rate (gyro bias) state, random walk deg/s/sqrt(s) (0 = off)
mdr_kf_adapt_tau_s: 0.0     # kf: per-walk adaptive base variance from the innovations, time constant s (0 = off; not chosen by the nested CV)
mdr_kf_smooth: false        # kf: offline RTS smoothing of the offset (batch run_pdr only; not chosen: see GRIDS["nested_mdr_smooth"])
mdr_blend_nomdr: 0.0        # offline two-track blend: weight of the no-MDR Madgwick heading (0 = off; batch only; src/pdr/blend.py)
mdr_blend_std_deg: 0.0      # offline two-track blend, variance-weighted: no-MDR heading std, deg (0 = off; excludes mdr_blend_nomdr)
# gyro bias learned while the phone barely turns (time constant s, 0 = off): chosen by crossval nested=true
gyro_bias_tau_s: 20.0
gyro_static_rad_s: 0.1
# heading
heading_mode: auto          # auto | absolute | initial | gt_segment
declination_deg: 0.0
initial_heading: null
heading_average: true
# yaw-variance model (heading_var) of band/paper (and qsf/xio/magdip without kf): no effect in the default
# kf mode, whose heading_var is the offset filter's P (mdr_kf_drift_dps, mdr_kf_mag_std_deg... above)
gyro_noise: 0.003
gyro_bias_std: 0.005
gyro_bias_rw: 1.0e-4
mag_noise: 0.5
acc_noise: 0.3
mag_heading_floor_deg: 5.0
mag_tau_s: 1.0
align_heading_std_deg: 3.0
# added in quadrature to every step's yaw std (the heading_var that GES and the EKF read): the filter's own
# variance claims ~0.6 deg (median) while the MDR-PDR step heading is off by 4.7-5.2 deg rms (5.2 / 4.8 / 5.2)
# against the truth on simulated city walks seeds 10-12 (python -m src.localize walk.seed=10; seeds 0-2 are
# the reported ones): sqrt(5.0^2 + 0.6^2) ~ 5 deg
heading_std_floor_deg: 5.0
# heuristic drift elimination (src/pdr/hde.py; pdr=kf_hde, pdr=kf_blend_hde): off by default -- it needs the
# building's axis to pay (hde_axis_deg, deg CCW from east; with the IPIN venue's, nested 2.50 m against the
# causal default's 4.42 m; null = estimated from the walk, which gains nothing there)
hde: false
hde_axis_deg: null
hde_gain: 0.2
hde_straight_deg: 10.0
hde_window: 3
hde_snap_deg: 15.0
hde_min_length_m: 30.0
start: auto                 # auto | recording | gt
