# The paper's best model (Manglik et al., IROS 2019): multi-stream VGG-16 with shared weights
# over 6 frames, concat fuser, regression head, SGD lr 0.001, batch 24, flips and stereo pairs.
# Meant for a GPU. Starts from ImageNet/VOC VGG-16 weights when you point
# model.backbone_args.pretrained at a local torchvision vgg16 state dict.
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: msvgg6}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: msvgg6, offline: true}
model:
  backbone: vgg16
  backbone_args:
    image_size: 224
    pretrained: null
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: regression
  head_args:
    hidden_features: 2048
    dropout: 0.5
  num_frames: 6
  optimizer:
    class_path: torch.optim.SGD
    init_args:
      lr: 0.001
data:
  source:
    class_path: SyntheticWorld
    init_args:
      seed: 0
      num_recordings: 120
      duration_s: 30.0
      image_size: 224
      stereo: true
  batch_size: 24
  num_workers: 4
  flip_p: 0.5
  stereo: true
test_after_fit: true
