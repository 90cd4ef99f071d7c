# The scene-classification stage before fine-tuning on Places365 (`pretrain_stage=places365`, set
# pretrain_stage.data.root): conf/task/pretrain.yaml and conf/data/places365.yaml composed here;
# its best checkpoint becomes backbone.init_from of the fine-tuning (src/training/stages.py).
defaults:
  - /task@task: pretrain
  - /data@data: places365
  - _self_
trainer:
  max_epochs: 30      # merged onto the run's trainer
