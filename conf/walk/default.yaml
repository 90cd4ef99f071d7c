# A pedestrian walk through the city's TEST district -> src.localization.walk.WalkConfig
# (~1.5 km, ~20 min: dense blocks, intersections, a park crossing, the lakeside loop, stops).
# Sensor levels are MEASURED, once, on the real phone recordings in ../shared/data/imu with
# `benchmarks/measure_imu_noise.py` (quietest 1-s windows with mean |gyro| < 0.1 rad/s, per-axis
# std after a linear detrend, median over windows and axes; IPIN 2023 T3 Trial01-rep01, Trial02-,
# Trial03-, Trial22-rep01, phone in hand). They are fixed here; never tune them to make a method win.
_target_: src.localization.walk.WalkConfig
seed: 0
length_m: 1500.0
region: test               # never seen in training
park: true                 # cross a park block (no database coverage inside)
lakeside: true             # loop along the lake promenade into the uncovered block east of the district
lateral_m: 1.5             # walker keeps 1.5 m right of the street centreline (database images lie on it)
turn_radius_m: 1.5         # rounded corners: yaw rate v / r ~ 50 deg/s at 1.3 m/s
stand_s: 4.0               # standing still at start and end (the MDR reference is learned there)
stop_prob: 0.3             # stop at 30 % of the intersections ...
stop_s: [3.0, 8.0]         # ... for 3-8 s (waiting to cross)
# gait
cadence: [1.7, 2.0]        # the walker's own step frequency (Hz), drawn per walk
step_freq: [1.6, 2.1]      # step-to-step frequency stays in this band (AR(1) around the cadence)
step_freq_std: 0.06
step_length: 0.72          # m at 1.85 Hz
step_length_per_hz: 0.25   # longer steps at higher cadence
step_length_std: 0.03
weinberg_k: 0.45           # walker's K on the 0.15-s smoothed vertical force = DEFAULT_WEINBERG_K, calibrated on IPIN Trial01
surge: 0.8                 # forward acceleration oscillation at the step frequency (m/s^2)
sway_acc: 0.4              # lateral acceleration at the stride frequency (m/s^2)
sway_yaw_deg: 2.0          # body yaw sway amplitude at the stride frequency
sway_roll_deg: 2.0
bob_pitch_deg: 1.0
phone_tilt_deg: 87.0       # held in front, nearly upright: the back camera looks ahead, 3 deg down
phone_height_m: 1.4
# sensors (100 Hz)
fs: 100.0
acc_noise: 0.10            # m/s^2; measured: 0.06-0.17 per axis (median ~0.11) on the IPIN quiet windows
gyr_noise: 0.028           # rad/s per sample; measured 0.017-0.045 per axis (median ~0.028; hand tremor included)
gyr_bias_std: 0.004        # rad/s turn-on bias; measured per-axis means 0.000-0.011 (typ. 0.003)
gyr_bias_rw: 3.0e-4        # rad/s/sqrt(s); spread of the window means 0.003-0.006 rad/s over ~200 s -> 0.004/sqrt(200)
mag_noise: 0.35            # uT; measured 0.29-0.42 per axis
hard_iron: [-0.5, 0.5, -0.6]   # uT residual after Android's calibration: sphere fit of Trial02/22 (offsets 0.2-0.9 uT)
soft_iron_std: 0.02        # residual of the sphere fit, 1.2-1.3 uT on 25-40 uT (~3-5 %) -> 2 % per matrix entry
field_ut: 51.5             # Earth field at Pittsburgh (the city's UTM zone; IGRF ~51.5 uT)
dip_deg: 66.5              # IGRF inclination at Pittsburgh
declination_deg: -8.6      # IGRF declination at Pittsburgh (the PDR is told it, as an app would be)
# magnetic dipoles fixed in the city (seeded by the city seed only): moments chosen once so that
# the |B| deviation along the default walk (p50 0.9, p95 5.3 uT, seed 0) matches the mildest real
# recording (IPIN Trial22: |B| - median at p50 1.2, p95 6.1 uT; Trial03: 2.3 / 7.2; the museum
# walks Trial01/02 reach 3.2-4.3 / 11.5-12.8 uT)
dipoles:
  lamp_moment: [900.0, 2400.0]     # A m^2, induced along the Earth field, at every lamp post of the city
  lamp_height: 3.0
  car_spacing_m: 18.0              # parked cars along both curbs (mean gap)
  car_moment: [600.0, 1800.0]
  car_height: 0.6
  car_lateral_m: 4.0
  steel_styles: [glass_office, parking_garage, corrugated_metal, warehouse]
  steel_moment: [9000.0, 24000.0]  # one per steel facade, 1 m behind the wall
  steel_height: 3.0
  steel_depth_m: 1.0
  radius_m: 30.0
# checkpoints (surveyed-point-like, errors are also reported there) and beacons (camera frames)
checkpoint_every_m: 20.0
beacons:
  mode: every              # every | landmarks | list | none
  every_m: 40.0            # every N metres walked ...
  offset_m: 20.0           # ... starting here
  times: []                # mode=list: beacon times (s)
  landmark_range_m: 30.0   # mode=landmarks: a landmark facade within this range ...
  landmark_half_fov_deg: 25.0   # ... and this angle of the camera axis
condition: day             # day | sunset | night | mixed (per beacon)
camera_yaw_jitter_deg: 3.0
camera_pitch_jitter_deg: 2.0
eye_height_jitter_m: 0.05
