# ResNet-18 + 3D-convolution fuser over 6 frames: one of the framework's other temporal fusers,
# on the paper's recipe so it compares with configs/paper/msvgg6.yaml (MAE 0.753 ± 0.687 s in
# the paper, DESIGN.md §1). The 6 frames' 512x7x7 maps go through Conv3d 3x3x3 512 -> 256, BN,
# ReLU, then an average over time and space feeds the regression head.
# SGD lr 0.001, batch 24, 224 px, ImageNet normalisation (done by the backbone), flips, stereo.
# ImageNet weights: model.backbone_args.pretrained = a local torchvision resnet18 state dict.
# Other window lengths: --model.num_frames K (the data follows).
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet18_conv3d6}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet18_conv3d6, offline: true}
model:
  backbone: resnet18
  backbone_args:
    image_size: 224
    pretrained: null
  fuser: conv3d
  fuser_args:
    channels: 256
    kernel_time: 3
    num_layers: 1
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
  # The synthetic world at 224 px by default (shared by every paper config, generated once into
  # $TTCZOO_HOME); for the real dataset: --data.source Recordings --data.source.path /path/to/recordings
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
