# MSGC-Net backbone (this paper). 1.11 M params / 180.21 M MACs with NetVLAD(K=64) at 3x224x224
# under the paper's thop convention (backbone + the soft-assignment conv), 181.44 M with the
# NetVLAD aggregation (python -m src.complexity).
_target_: src.models.backbones.msgc.MSGCBackbone
name: msgc                 # a label (logs, checkpoint checks); the _target_ builds the backbone
pretrained: false          # no ImageNet weights exist for MSGC; use init_from (Places365 pretraining)
weights: null              # local state dict of the backbone
init_from: null            # this project's pretraining/fine-tuning checkpoint
trainable_from: null       # null = train everything; or stem / block1..block4 / a layer index
# architecture
stem_channels: [16, 32, 48]   # 3x3 stride-2 convs (+BN+ReLU): total stride 8
widths: [48, 96, 192, 384]    # output channels of the 4 MSGC blocks (last = local descriptor dim D)
strides: [1, 2, 1, 2]         # alternating block strides -> feature map stride 32 (7x7 at 224)
expansions: [2, 2, 3, 3]      # bottleneck expansion inside each block
groups: 8                     # channel groups g of the dilated group convolutions
spatial_groups: null          # groups of the strided 3x3 conv between the modules (null = depth-wise)
dilations: [1, 2, 3]          # dilation set D (branch outputs summed)
pointwise_ratio: 0.5          # share of each MSGC module's output from the point-wise branch X_P
