# Manglik et al. (IROS 2019), row "single-image VGG-16": MAE 0.879 ± 0.762 s on the
# near-collision dataset (DESIGN.md §1). One frame through VGG-16's conv trunk, the paper's concat
# fuser over that one frame (3x3 conv 512 -> 16, flatten: 16x7x7 = 784) and regression head.
# Paper recipe: SGD lr 0.001, batch 24, 224 px, ImageNet normalisation (done by the backbone),
# flips and stereo pairs. The paper starts from pretrained VGG-16 weights: point
# model.backbone_args.pretrained at a local torchvision vgg16 state dict (nothing downloads).
# Frame sweep (Table I): --model.num_frames K for K = 1 ... 9 (the data follows).
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: vgg16_single}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: vgg16_single, offline: true}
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
  num_frames: 1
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
