# GhostNet (timm ghostnet_100) stem + blocks up to the 960-channel stage, D=960.
_target_: src.models.backbones.ghostnet.GhostNetBackbone
name: ghostnet             # a label (logs, checkpoint checks); the _target_ builds the backbone
pretrained: false          # true: timm ImageNet weights from the HF hub (needs internet); offline use weights=PATH
weights: null
init_from: null
trainable_from: null       # conv_stem / stage0..stage9 (blocks) or an integer
