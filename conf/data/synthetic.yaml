# The embedded synthetic city (default): generated on first use, cached under paths.data_dir,
# written in the Pitts30k dbStruct layout (read by the same loader as the real dataset).
name: synthetic
preset: demo                # demo (make demo, the default) | small (the paper_synthetic sweep) | tiny (tests)
seed: 0
overrides: {}               # difficulty/size knobs of the preset, e.g. {query_offset_max: 15}
root: ${city_dir:${paths.data_dir}/synthetic,${.preset},${.seed},${.overrides}}   # <preset>_seed<seed>[_<hash of overrides>]
prepare:
  _target_: src.data.synthetic.prepare
  root: ${..root}
  preset: ${..preset}
  seed: ${..seed}
  overrides: ${..overrides}
splits:
  train:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/synthetic_train.mat
    root: ${...root}
    condition_pattern: '_(day|sunset|night)\.[a-z]+$'
  val:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/synthetic_val.mat
    root: ${...root}
    condition_pattern: '_(day|sunset|night)\.[a-z]+$'
  test:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/synthetic_test.mat
    root: ${...root}
    condition_pattern: '_(day|sunset|night)\.[a-z]+$'
# scene-classification set (Places365 file-list layout) for task=pretrain
scenes:
  _target_: src.data.places365.build_places365
  _partial_: true
  root: ${..root}/places365
  layout: torchvision
