# python -m src.data.synthetic [root=DIR] preset=small seed=0 [workers=2] [force=true] [KNOB=VALUE ...]
# Generates (or reuses, when the config is unchanged) the synthetic city (src/data/synthetic/job.py).
defaults:
  - _self_
  - paths: default    # paths.data_dir: where root=null puts the city, as data=synthetic (PDR_VPR_ROOT moves both)
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

# the folder of this city; null: the one data=synthetic uses for these settings,
# ${paths.data_dir}/synthetic/<preset>_seed<seed>[_<hash of the knobs that differ from the preset>]
# (paths.data_dir: $PDR_VPR_ROOT/data, else ./data; src/data/synthetic/naming.py)
root: null
preset: small         # tiny | small | demo (src/data/synthetic/config.py)
seed: 0
workers: 2            # rendering processes (the output does not depend on them)
force: false          # regenerate even when the manifest matches (true / false)
progress: true        # true / false

# The city's knobs, every other key: null keeps the preset's value (e.g. db_spacing=20.0
# 'condition_mix={day:1.0}'); exactly the keys of preset_config(), pinned by tests/data/test_synthetic_prepare.py.
grid_rows: null
train_cols: null
val_cols: null
test_cols: null
block_min: null
block_max: null
road_width: null
sidewalk_width: null
facade_min: null
facade_max: null
n_styles: null
street_style_prob: null
repeat_frac: null
park_frac: null
lakeside: null
n_landmarks: null
tree_street_frac: null
tree_spacing: null
lamp_spacing: null
image_width: null
image_height: null
fov_deg: null
eye_height: null
view_distance: null
jpeg_quality: null
db_spacing: null
db_yaws: null
db_yaw_jitter_deg: null
db_lateral: null
db_condition: null
queries_train: null
queries_val: null
queries_test: null
query_offset_min: null
query_offset_max: null
query_lateral_max: null
condition_mix: null
train_condition_mix: null
query_pitch_jitter_deg: null
query_height_jitter: null
query_fov_jitter_deg: null
exposure_jitter: null
white_balance_jitter: null
blur_prob: null
blur_sigma_max: null
occluder_rate: null
occluder_max: null
noise: null
night_lit_windows: null
places_size: null
places_train_per_class: null
places_val_per_class: null

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
