# Datasets in the deep-visual-geo-localization-benchmark layout (VPR-datasets-downloader):
#   root/images/{train,val,test}/{database,queries}/@easting@northing@...@.jpg
name: utm_folders
root: ???
expected_layout: "root/images/{train,val,test}/{database,queries}/@easting@northing@...@.jpg"
prepare: null
splits:
  train: {_target_: src.data.sources.load_utm_folders, root: '${...root}', split: train}
  val: {_target_: src.data.sources.load_utm_folders, root: '${...root}', split: val}
  test: {_target_: src.data.sources.load_utm_folders, root: '${...root}', split: test}
scenes: null
