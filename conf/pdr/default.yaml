# MDR-PDR parameters -> src.pdr.config.PDRConfig (see its docstring for where each default comes from)
_target_: src.pdr.config.PDRConfig
# step detection: sliding mean of |a| (window N), peaks > T_peak at least T_time apart
step_window_s: 0.15
peak_threshold: 10.4        # m/s^2
min_step_interval_s: 0.35
max_stride_s: 1.5
# Weinberg step length L = K (a_max - a_min)^(1/4); K calibrated on the IPIN 2023 walk
weinberg_k: 0.45
vertical: auto              # auto | attitude | magnitude
step_length_rel_std: 0.15
# Madgwick MARG
beta: 0.05
beta_init: 1.0
init_s: 1.0
forward_axis: [0.0, 1.0, 0.0]
# magnetic disturbance rejection
use_mdr: true
mdr_mode: band              # band | paper
mdr_window_s: 1.0
mdr_t_m: 5.0                # uT
mdr_t_i_deg: 10.0
mdr_hold_s: 2.0
mdr_paper_t_m: null
mdr_paper_t_i_deg: null
mdr_ref: static             # static | window | given
mdr_m_ref: null
mdr_i_ref_deg: null
mdr_ref_window_s: 2.0
mdr_ref_t0: null
mdr_ref_search_s: 60.0
mdr_static_gyr: 0.25
# heading
heading_mode: auto          # auto | absolute | initial | gt_segment
declination_deg: 0.0
initial_heading: null
heading_average: true
# yaw-variance model
gyro_noise: 0.003
gyro_bias_std: 0.005
gyro_bias_rw: 1.0e-4
mag_noise: 0.5
acc_noise: 0.3
mag_heading_floor_deg: 5.0
mag_tau_s: 1.0
align_heading_std_deg: 3.0
start: auto                 # auto | recording | gt
