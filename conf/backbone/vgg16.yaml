# VGG16 (torchvision) cropped at conv5_3 before its ReLU, D=512.
_target_: src.models.backbones.vgg16.VGG16Backbone
name: vgg16                # a label (logs, checkpoint checks); the _target_ builds the backbone
pretrained: false          # true: torchvision ImageNet weights (needs internet); offline use weights=PATH
weights: null              # local state dict (full torchvision vgg16 or the cropped backbone)
init_from: null            # this project's checkpoint
trainable_from: conv5      # NetVLAD protocol: conv5_1 onwards trained, conv1-conv4 frozen -- needs weights for them
                           # (pretrained / weights / init_from / a pretrain_stage), else an error: set null
