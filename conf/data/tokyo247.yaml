# Tokyo 24/7 (evaluation only): root/datasets/tokyo247.mat, database cutouts under root/
# (listed as .jpg, stored as .png), queries under root/query/. Recall is also split by
# day / sunset / night and the 12 cutouts of a panorama are merged by non-max suppression.
name: tokyo247
root: ???
expected_layout: "root/datasets/tokyo247.mat, database cutouts (.png) under root/, queries under root/query/"
prepare: null
splits:
  test:
    _target_: src.data.sources.load_tokyo247
    mat_path: ${...root}/datasets/tokyo247.mat
    root: ${...root}
scenes: null
