# Ablation: PDR without magnetic disturbance rejection (alpha always 1)
defaults:
  - default
use_mdr: false
