# AlexNet (torchvision) cropped at conv5 before its ReLU, D=256.
_target_: src.models.backbones.alexnet.AlexNetBackbone
name: alexnet              # a label (logs, checkpoint checks); the _target_ builds the backbone
pretrained: false          # true: torchvision ImageNet weights (needs internet); offline use weights=PATH
weights: null
init_from: null
trainable_from: null       # e.g. conv5 (NetVLAD protocol for AlexNet trains conv5 only)
