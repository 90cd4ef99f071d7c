# A short walk for tests and the demo's quick stage: ~150 m of test-district streets, no excursions.
defaults:
  - default
length_m: 150.0
park: false
lakeside: false
stop_prob: 0.2
beacons:
  every_m: 30.0
  offset_m: 15.0
