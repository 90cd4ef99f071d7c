# Places365 for task=pretrain. layout: torchvision (file lists + data_256/ val_256/, small=True)
# or easyformat (root/train/<class>/*.jpg, root/val/<class>/*.jpg).
name: places365
root: ???
prepare: null
splits: {}
scenes:
  _target_: src.data.places365.build_places365
  _partial_: true
  root: ${..root}
  layout: auto
