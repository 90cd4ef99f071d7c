# The scene-classification stage before fine-tuning, on this run's own data's scene set (the
# embedded city carries a Places365-layout one): `pretrain_stage=scenes`. Its best checkpoint
# becomes backbone.init_from of the fine-tuning (src/training/stages.py). `task` is
# conf/task/pretrain.yaml composed here (override its keys as pretrain_stage.task.*), `trainer`
# is merged onto the run's trainer and `backbone` onto its backbone, outputs go to <output_dir>/pretrain.
defaults:
  - /task@task: pretrain
  - _self_
data: null            # null: the run's own data
trainer:
  max_epochs: 30      # merged onto the run's trainer
backbone:             # merged onto the run's backbone
  trainable_from: null  # the stage trains every layer (the run's trainable_from is fine-tuning's;
                        # VGG16's conv5 would keep conv1-conv4 at random init); set it here to freeze
