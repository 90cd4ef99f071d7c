# python -m src.export ckpt_path=CKPT format=onnx [output=PATH] — descriptor model for deployment.
defaults:
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

ckpt_path: ???            # fine-tuning checkpoint (model_cfg hyper-parameter + model.* weights)
format: onnx              # onnx | torchscript
output: null              # default: the checkpoint path with .onnx / .pt
image_size: [224, 224]    # (H, W) of the tracing input; batch, height and width stay dynamic
opset: 17
fuse_dilations: false     # MSGC: fold the parallel dilated convolutions into one (identical) conv
check: true               # compare the runtime output with torch on a random batch
tolerance: 1.0e-4         # max cosine distance accepted by the check
num_threads: 2

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
