# Pittsburgh 30k (NetVLAD release). Set root to the folder holding the images and `datasets/`:
#   root/datasets/pitts30k_{train,val,test}.mat, root/<db images>, root/queries_real/<queries>
# For Pitts250k point mat_name at pitts250k.
name: pitts30k
root: ???
expected_layout: "root/datasets/pitts30k_{train,val,test}.mat, database images under root/, queries under root/queries_real/"
mat_name: pitts30k
prepare: null
splits:
  train:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/${...mat_name}_train.mat
    root: ${...root}
  val:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/${...mat_name}_val.mat
    root: ${...root}
  test:
    _target_: src.data.sources.load_pitts
    mat_path: ${...root}/datasets/${...mat_name}_test.mat
    root: ${...root}
scenes: null
