# pdr=kf_blend (the RTS-smoothed Kalman offset filter blended with the no-MDR Madgwick heading) followed
# by heuristic drift elimination (src/pdr/hde.py): straight steps are pulled onto the building's axes.
# Give the building's axis, degrees CCW from east in the output frame (any of its four directions), e.g.
# from the floor plan: pdr.hde_axis_deg=21.1 for the IPIN 2023 venue (src.pdr.hde.axis_of_points on the
# dev log Trial01 rep01's POSI points). Left null, the axis is estimated from the walk itself, which
# gains nothing on the IPIN logs. Parameters: the choice of the nested procedure on all fifteen IPIN logs
# of ipin2023/more/ over the grid GRIDS["nested_mdr_blend_hde"] (every nested_mdr_blend candidate with
# and without 9 HDE points; python -m src.pdr.crossval nested=true grid=nested_mdr_blend_hde): blend
# family + HDE, gain 0.2, gaps up to 15 deg, no gyro-bias learning, 3 deg/uT. Nested leave-one-route-out
# on those logs with the axis 21.1: mean p75 (points after the start, session 23, declination 4.0) 2.19 m against 2.36 m
# for PDR without MDR with HDE (0.93x; worst log +0.65 m) and 3.84 m without either. Batch run_pdr only (the blend is offline).
defaults:
  - kf_blend
hde: true
hde_axis_deg: null
hde_gain: 0.2
hde_snap_deg: 15.0
hde_straight_deg: 10.0
hde_window: 3
gyro_bias_tau_s: 0.0
mdr_kf_deg_per_ut: 3.0
