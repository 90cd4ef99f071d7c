# No scene-classification stage before fine-tuning (the default; leftover pretrain_stage.* settings
# of an experiment are ignored).
