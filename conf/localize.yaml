# @package _global_
# `python -m src.localize` -- localisation end to end, three modes:
#   (default)                       simulated walk through the city's test district: IMU -> MDR-PDR,
#                                   beacon frames -> VPR (vpr=model|oracle|simulated) -> fusion; the
#                                   paper's ablation over `walks` seeds (src.localization.ablation)
#   recording=IMU photos=DIR database=DIR   a real walk with photos (src.localization.recorded)
#   recording=IMU                   the semi-real ablation on a recording with ground-truth points:
#                                   real IMU + simulated candidate lists (src.localization.semireal; also
#                                   `python -m src.fusion recording=...`)
defaults:
  - _self_
  - paths: default
  - hydra: default
  - fusion: default
  - pdr: default
  - walk: default
  - vpr: model

task_name: localize
# ---- simulated walk (default mode)
ckpt_path: null           # vpr=model: checkpoint of the place model (any backbone)
walks: 3                  # walk seeds walk.seed .. walk.seed + walks - 1 (mean ± std over them)
data:                     # the synthetic city whose test split is the database
  root: ${city_dir:${paths.data_dir}/synthetic,${.preset},${.seed},${.overrides}}   # as conf/data/synthetic.yaml
  preset: demo            # used only to generate the city when root has none (the demo's city)
  seed: 0
  overrides: {}
methods:                  # fused methods: name -> {base: paper | fusion, overrides of that FusionConfig}
  PDR-VPR (top1): {base: paper, mode: top1}    # paper: the paper's position-only KF (fusion=paper, or its defaults)
  PDR-VPR (voted): {base: paper, mode: voted}
  PDR-VPR (GES): {base: paper, mode: ges}
  PDR-VPR (EKF): {base: fusion}                # the composed fusion= config (default filter); skipped if it is the KF;
                                               # its row is named after the filter: "PDR-VPR (PF)" with fusion=pf
tensorboard: true
# fix std of the extended filters (sets fusion.obs_std; src.localization.fix_noise): auto = the VPR source's own
# right-fix error (vpr=model: per-axis RMS of the checkpoint's rank-1 offsets within 25 m on the city's validation
# queries, cached; oracle: vpr.noise; simulated / semi-real: sim.true_noise; candidates=measured: the measured
# offsets; a real walk with photos: fusion.obs_std as composed) | a std in metres | null (fusion.obs_std as composed)
fix_std: auto
# ---- IMU reader options of every mode that reads a recording (a real walk with photos, the semi-real ablation,
# candidates=measured; each log of a folder), the same options as python -m src.pdr (conf/pdr.yaml)
allow_gaps: false         # interpolate across gaps > max_gap_s (and keep the span all sensors cover) instead of failing
max_gap_s: 0.5
units: null               # source units, e.g. units={acc: g, gyr: deg/s, mag: uT} (null: canonical or the header's)
acc_unit: null            # shorthands: acc_unit=g gyr_unit=deg/s mag_unit=nT
gyr_unit: null
mag_unit: null
# ---- real walk with photos (Q's src.localization.recorded)
photos: null
database: null
recorded:                 # -> src.localization.recorded.RecordedConfig
  photo_times: null       # CSV name,t (s, recording clock); null: EXIF DateTimeOriginal - recording_start
  recording_start: null   # ISO date-time of the recording's t=0 on the camera clock (no zone = as EXIF, UTC)
  clock_offset_s: 0.0     # added to every photo time
  start_xy: null          # [east, north] start in the database frame; null: the first confident fix
  start_t: null           # time of start_xy (null: the recording's first sample); only with start_xy
  min_support: 3          # confident fix: >= 3 of the top fix_top candidates within support_radius
  fix_top: 5
  support_radius: 10.0
  k: 25                   # candidates per photo
  image_size: [120, 160]  # (H, W) for database images and photos (as src.evaluate / src.retrieve)
  batch_size: 32
  database_csv: null      # positions CSV (null: the single *.csv beside the database images)
  cache_dir: null         # descriptor/index cache (null: <database>/.pdr_vpr_index/)
  index: exact            # exact | ivf | hnsw | auto
  truth: null             # optional CSV t,east,north (database frame): errors per method in the table
  format: auto            # IMU reader: auto | ipin | phyphox | csv
  csv_layout: null        # CSV column map: oxford | xio | {t: 0, acc: [1,2,3], gyr: [4,5,6], mag: [7,8,9]} (null: a
                          # preset, else the header's names acc_x.. gyr_x.. mag_x.., else t + acc in columns 0-3)
  time_unit: null         # CSV time column unit: s | ms | us | ns (null: the layout's, s)
  origin_wgs84: null      # [lat, lon] of the database frame for lat/lon positions (null: first geotagged db image)
# ---- semi-real ablation: real IMU walk + simulated VPR candidate lists at every other
# ground-truth point, scored at the held-out points (75th-percentile error, mean ± std over seeds)
recording: null           # IMU recording with ground-truth points, e.g. ../shared/data/imu/ipin2023
candidates: simulated     # simulated (rank-1 probability p, the sweep ps) | measured (ckpt_path's top-25 on the
                          # city's test queries, offsets re-applied at the recording's points; no p sweep)
measured_retrievals: null # candidates=measured: a measured.npz of an earlier run instead of ckpt_path
p: 0.7                    # probability that the rank-1 candidate is the right place
seeds: 20                 # seeds 0..seeds-1 of the candidate simulation
ps: [0.3, 0.5, 0.7, 0.9]  # rank-1 probabilities of the sweep table
oracle: true              # plus the oracle column (the right place at rank 1 of every list)
output: null              # output folder (null: run dir)
plots: true
compare_white: true       # also run top1 / GES with the paper's white-noise error accumulation
ext_base: MDR-PDR         # the PDR the extended filters (EKF, PF, EKF + RTS) fuse: MDR-PDR | PDR (without MDR)
sim:
  _target_: src.localization.semireal.SimConfig
  p: ${p}
  k: 25
  obs_every: 2            # every other ground-truth point gets an observation, the rest are scored
  obs_offset: 0
  true_noise: 1.0         # right place: truth + N(0, 1 m^2) (offset of the nearest reference image)
  near_miss_frac: 0.3     # lower ranks: near misses 1.5..5 m from the truth
  near_miss_min: 1.5
  near_miss_max: 5.0
  confusable_frac: 0.5    # wrong candidates: other ground-truth points (confusable places) or random far
  far_min: 10.0
  area_margin: 20.0
  true_in_list: 0.8       # rank 1 wrong: right place at rank 2..true_rank_max with this probability
  true_rank_max: 5
  wrong_cluster_frac: 0.3 # rank 1 wrong: lower ranks that are further images of that wrong place
hydra:
  callbacks:
    combine_localize:     # a multirun (-m ckpt_path=A,B / walk.condition=day,night / recording=A,B seeds=5,20)
                          # -> one combined.md, a row per job (localize.json, ablation[_all].json, measured.json
                          # or recorded.json)
      _target_: src.localization.multirun.CombineLocalize
