# PDR without MDR on the Madgwick MARG filter (magnetometer always used, beta = 0.05): the
# "PDR without MDR" of the issue-10 comparison (mean p75 3.83 m on ipin2023/more/, gyro bias learned
# as in the default).
defaults:
  - default
mdr_mode: band
use_mdr: false
