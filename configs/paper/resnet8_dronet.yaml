# Manglik et al. (IROS 2019), row "DroNet (ResNet-8)": MAE 1.099 ± 0.842 s on the
# near-collision dataset (DESIGN.md §1). DroNet's ResNet-8 (Loquercio et al., RA-L 2018) on one
# gray 200x200 frame in [0, 1], as DroNet (the backbone converts RGB to gray and scales it),
# trained from scratch as in the paper; the concat fuser over that frame (3x3 conv 128 -> 16,
# flatten: 16x7x7 = 784) and the paper's regression head. SGD lr 0.001, batch 24, flips, stereo.
# To start from DroNet's published weights instead:
# --model.backbone_args.pretrained ../shared/dronet/model_weights.h5. The world is rendered at
# 224 px (shared with the other paper configs) and frames are resized to 200 px.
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
      init_args: {save_dir: runs, name: resnet8_dronet}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet8_dronet, offline: true}
model:
  backbone: resnet8
  backbone_args:
    image_size: 200
    in_channels: 1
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
