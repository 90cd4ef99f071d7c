# The causal Kalman offset filter (streaming OK) followed by heuristic drift elimination
# (src/pdr/hde.py): straight steps are pulled onto the building's axes. Give the building's axis,
# degrees CCW from east in the output frame (any of its four directions), e.g. from the floor plan:
# pdr.hde_axis_deg=21.1 for the IPIN 2023 venue (src.pdr.hde.axis_of_points on the dev log Trial01
# rep01's POSI points); left null, the axis is estimated from the walk, which gains nothing on the IPIN
# logs. Parameters: the choice of the nested procedure on all fifteen IPIN logs of ipin2023/more/ over
# GRIDS["nested_mdr_hde"] (the 59 nested_mdr candidates with and without 9 HDE points; python -m
# src.pdr.crossval nested=true grid=nested_mdr_hde; declination 4.0 deg): kf + HDE, magnetometer base std
# 15 deg, 3 deg/uT, field-direction term 1, gain 0.5, gaps up to 20 deg. Nested leave-one-route-out on those
# logs with the axis 21.1: mean p75 (points after the start, session 23) 2.50 m against 2.36 m for PDR without
# MDR with HDE (1.06x: the MDR does not pay; worst log +5.95 m, T03 repetition 2, whose fold picks 10 deg/uT)
# and 3.84 m without either; every fold picks kf + HDE. (With the wrong declination 3.5 used until session 22:
# field-direction term 3, 2.06 against 2.44 m.)
defaults:
  - default
mdr_mode: kf
mdr_kf_drift_dps: 0.3
mdr_kf_mag_std_deg: 15.0
mdr_kf_deg_per_ut: 3.0
mdr_kf_deg_per_dip_deg: 0.0
mdr_kf_qsf_gain: 1.0
mdr_qsf_window_s: 0.5
hde: true
hde_axis_deg: null
hde_gain: 0.5
hde_snap_deg: 20.0
hde_straight_deg: 10.0
hde_window: 3
