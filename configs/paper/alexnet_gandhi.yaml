# Manglik et al. (IROS 2019), row "Gandhi et al. (AlexNet)": MAE 0.884 ± 0.818 s on the
# near-collision dataset (DESIGN.md §1). The single-image AlexNet of Gandhi, Pinto and Gupta,
# Learning to Fly by Crashing (IROS 2017), with its classifier replaced by ttczoo's TTC parts: the
# concat fuser over one frame (3x3 conv 256 -> 16, flatten: 16x6x6 = 576) and the paper's
# regression head. Recipe as the paper's: SGD lr 0.001, batch 24, 224 px, ImageNet normalisation
# (done by the backbone), flips and stereo pairs. Gandhi et al. start from ImageNet weights: point
# model.backbone_args.pretrained at a local torchvision alexnet state dict (nothing downloads).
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
      init_args: {save_dir: runs, name: alexnet_gandhi}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: alexnet_gandhi, offline: true}
model:
  backbone: alexnet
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
