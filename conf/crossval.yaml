# @package _global_
# Leave-one-route-out cross-validation of the PDR parameters on IMU logs with ground-truth points:
#   python -m src.pdr.crossval [folder=DIR] [grid=mdr] [out=cv.json]     # single level
#   python -m src.pdr.crossval nested=true                              # nested: the honest figure
#   python -m src.pdr.crossval nested=true grid=nested_mdr_smooth       # + the offline RTS smoother (pdr=kf_smooth)
#   python -m src.pdr.crossval nested=true grid=nested_mdr_blend        # + the two-track blend (pdr=kf_blend)
#   python -m src.pdr.crossval nested=true grid=nested_mdr_blend_var    # + its variance-weighted variant
#   python -m src.pdr.crossval nested=true grid=nested_mdr_hde          # + heuristic drift elimination, both sides (pdr=kf_hde)
#   python -m src.pdr.crossval nested=true grid=nested_mdr_blend_hde    # the blend + HDE (pdr=kf_blend_hde)
# (src.pdr.crossval; a route's repetitions never sit on both sides of a split)
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: crossval
folder: ../shared/data/imu/ipin2023/more   # the IPIN 2023 logs (plain or .xz); routes from the file names
grid: mdr                 # a key of src.pdr.crossval.GRIDS (nested: mdr means nested_mdr)
declination: 4.0          # degrees east; IPIN 2023 venue, June 2023 (WMM2020 +4.01, IGRF-13 +3.92)
hde_axis: 21.1            # building axis for the HDE candidates (*_hde grids), deg CCW from east: the IPIN 2023
                          # venue's, from the dev log Trial01 rep01's POSI polyline (src.pdr.hde.axis_of_points;
                          # that file is not in ipin2023/more/); null = each walk estimates its own
limit: 0                  # only the first N candidates of the grid (quick runs); 0 = all
out: null                 # JSON with the per-log table
nested: false             # nested leave-one-route-out: MDR-PDR on `grid` against PDR without MDR (nested_nomdr)
max_worse: null           # nested only: m; the MDR parameter choices keep every TRAINING log within this of PDR
                          # without MDR (the issue's 1 m; null = the plain lowest-mean rule)
