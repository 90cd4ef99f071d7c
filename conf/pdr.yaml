# @package _global_
# MDR-PDR on one IMU recording:
#   python -m src.pdr recording=PATH [format=auto|ipin|ilc|phyphox|csv] [output=out.json]
# Writes the JSON report (steps, distance, per-step t/x/y/heading/length, ground-truth errors) and
# <output stem>_trajectory.png next to it; prints a one-line summary. Any PDRConfig field can be
# overridden as pdr.<field>=..., e.g. pdr.use_mdr=false pdr.declination_deg=4.0
# pdr.heading_mode=gt_segment; presets: pdr=no_mdr | pdr=paper.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - pdr: default

task_name: pdr
recording: ???          # GetSensorData .txt, ILC 2.0 path file, phyphox export folder, or CSV file
format: auto            # auto | ipin | ilc | phyphox | csv
output: null            # JSON path (null: <hydra run dir>/pdr.json; ending in /: DIR/pdr.json; ~ expanded); folder mode: the folder of pdr_folder.* when
                        # output is a folder or ends in /, else the folder this path is in
plot: true
# reader options
fs: 100.0               # common output rate, Hz (linear interpolation)
allow_gaps: false       # interpolate across gaps > max_gap_s instead of failing
max_gap_s: 0.5
csv_layout: null        # CSV preset (oxford | xio) or null = detect
time_unit: null         # CSV time column unit (s | ms | us | ns), null = the preset's, else s
units: null             # source units, e.g. units={acc: g, gyr: deg/s, mag: uT}
acc_unit: null          # shorthands: acc_unit=g gyr_unit=deg/s mag_unit=nT
gyr_unit: null
mag_unit: null
# known ground truth the file itself does not carry (e.g. from the dataset README)
gt_steps: null
gt_distance: null
closed_loop: false
