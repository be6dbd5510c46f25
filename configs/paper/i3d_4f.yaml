# Manglik et al. (IROS 2019), row "I3D, 4 frames": MAE 0.811 ± 0.642 s on the
# near-collision dataset (DESIGN.md §1). RGB Inception-I3D (Carreira and Zisserman, CVPR 2017) up
# to Mixed_5c over a 4-frame window (features 1x1024x7x7 at 224 px), averaged by the pool fuser,
# then the paper's regression head. SGD lr 0.001, 224 px, [-1, 1] normalisation (done by the
# backbone), flips and stereo pairs. Batch 24 as for VGG: 4 frames of I3D need less memory than
# 6 of VGG-16; lower data.batch_size if your GPU does not hold it. The paper starts from
# ImageNet-inflated / Kinetics weights: point model.backbone_args.pretrained at a local
# rgb_imagenet.pt of the PyTorch I3D port (nothing downloads).
# Frame sweep (Table I): --model.num_frames K for K = 1 ... 9 (time is pooled, any K works).
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: i3d_4f}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: i3d_4f, offline: true}
model:
  backbone: inception_i3d
  backbone_args:
    image_size: 224
    pretrained: null
  fuser: pool
  head: regression
  head_args:
    hidden_features: 2048
    dropout: 0.5
  num_frames: 4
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
