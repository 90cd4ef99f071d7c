# Real Lightning DDP. On GPUs: trainer=ddp trainer.devices=4.  On CPU (gloo; SyncBatchNorm is
# switched off there by src.train), e.g. in tests:
#   trainer=ddp trainer.accelerator=cpu trainer.devices=2 trainer.strategy=ddp_spawn
defaults:
  - default
strategy: ddp
accelerator: auto
devices: 2
num_nodes: 1
sync_batchnorm: true
use_distributed_sampler: true
