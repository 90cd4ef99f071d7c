# Ablation: the default heading filter without magnetic disturbance rejection (kf: every magnetometer
# sample gets the base variance, nothing is gated). For the Madgwick MARG filter without MDR use
# pdr=madgwick_no_mdr.
defaults:
  - default
use_mdr: false
