# Places365 for task=pretrain. layout: torchvision (file lists + data_256/ val_256/, small=True)
# or easyformat (root/train/<class>/*.jpg, root/val/<class>/*.jpg).
name: places365
root: ???
expected_layout: "torchvision: root/categories_places365.txt, places365_train_standard.txt, places365_val.txt, data_256/, val_256/; or easyformat: root/{train,val}/<class>/*.jpg"
prepare: null
splits: {}
scenes:
  _target_: src.data.places365.build_places365
  _partial_: true
  root: ${..root}
  layout: auto
