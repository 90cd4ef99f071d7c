# Offline MDR-PDR: the Kalman offset filter plus the RTS backward pass over the offset
# (mdr_kf_smooth, src/pdr/smooth.py; batch run_pdr only -- StreamingPDR and the streaming
# localizer refuse it). Parameters: the choice of the nested procedure on all fifteen IPIN logs of
# ipin2023/more/ over the fixed grid GRIDS["nested_mdr_smooth"]
# (python -m src.pdr.crossval nested=true grid=nested_mdr_smooth, declination 4.0 deg; kf family, drift
# 0.1 deg/sqrt(s), 10 deg/uT, gyro bias learned (20 s); with the wrong declination 3.5 used until session 22:
# no gyro-bias learning). Nested leave-one-route-out on those logs: mean p75 (points after the start,
# session 23) 3.52 m against 3.84 m for PDR without MDR (0.92x; the causal default's MDR: 4.42 m).
defaults:
  - default
mdr_mode: kf
mdr_kf_smooth: true
mdr_kf_drift_dps: 0.1
mdr_kf_mag_std_deg: 5.0
mdr_kf_deg_per_ut: 10.0
mdr_kf_deg_per_dip_deg: 0.0
mdr_kf_qsf_gain: 1.0
mdr_qsf_window_s: 0.5
gyro_bias_tau_s: 20.0
