# The previous default MDR: Madgwick MARG whose magnetometer term is switched off while the windowed
# field magnitude / inclination leave a band around the reference learned where the user stood still.
# Chosen on one IPIN log and one phyphox walk; on the fifteen IPIN logs of ipin2023/more/ it gives
# mean p75 6.83 m (python -m src.pdr.crossval).
defaults:
  - default
mdr_mode: band
mdr_hold_s: 2.0
gyro_bias_tau_s: 0.0     # the previous default had no gyro-bias learning
step_rel_threshold: 0.0  # nor the adaptive step threshold
