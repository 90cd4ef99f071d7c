# MobileNetV3-Large (torchvision) features up to the 960-channel last stage, D=960.
_target_: src.models.backbones.mobilenetv3.MobileNetV3Backbone
name: mobilenetv3          # a label (logs, checkpoint checks); the _target_ builds the backbone
pretrained: false          # true: torchvision ImageNet weights (needs internet); offline use weights=PATH
weights: null
init_from: null
trainable_from: null       # stage0..stage16 (index into features) or an integer
