# The scene-classification stage before fine-tuning on Places365 (`pretrain_stage=places365`, set
# pretrain_stage.data.root): conf/task/pretrain.yaml and conf/data/places365.yaml composed here;
# its best checkpoint becomes backbone.init_from of the fine-tuning (src/training/stages.py);
# `trainer` and `backbone` are merged onto the run's.
defaults:
  - /task@task: pretrain
  - /data@data: places365
  - _self_
trainer:
  max_epochs: 30      # merged onto the run's trainer
backbone:             # merged onto the run's backbone
  trainable_from: null  # the stage trains every layer (the run's trainable_from is fine-tuning's;
                        # VGG16's conv5 would keep conv1-conv4 at random init); set it here to freeze
