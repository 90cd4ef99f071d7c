# Every setting: 224x224 and 480x640, batch 1 and 8, NCHW and channels_last, fp32 and bf16 autocast.
models: [vgg16, alexnet, mobilenetv3, ghostnet, msgc, msgc-fused]   # msgc-fused: dilated branches folded
sizes: [[224, 224], [480, 640]]   # [H, W]
batches: [1, 8]
formats: [nchw, channels_last]
dtypes: [fp32, bf16]
threads: 2            # intra-op threads (torch.set_num_threads)
repeats: 5            # interleaved rounds
min_time: 0.4         # seconds per model and setting per round
