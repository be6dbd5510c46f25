# Table II on this CPU, row "I3D, 4 frames": Inception-I3D from scratch over 4 frames at 64 px, the
# pool fuser and the regression head.
seed_everything: 0
trainer:
  max_epochs: 6
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: runs/cpu, name: i3d_4f}
model:
  backbone: inception_i3d
  backbone_args:
    image_size: 64
    pretrained: null
  fuser: pool
  head: regression
  head_args:
    hidden_features: 256
    dropout: 0.5
  num_frames: 4
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      lr: 0.0005
      weight_decay: 0.05
  lr_scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 6
data:
  # The quickstart's world (cached after `make demo`): 160 recordings x 20 s at 64 px, stereo.
  source:
    class_path: SyntheticWorld
    init_args:
      seed: 0
      num_recordings: 160
      duration_s: 20.0
      image_size: 64
      stereo: true
  batch_size: 32
  num_workers: 2
  flip_p: 0.5           # the paper's augmentation: flips and stereo pairs
  stereo: true
  window_step: 12       # every 12th training window: an epoch is ~2,100 clips
  eval_window_step: 2   # the same val/test windows in every CPU config (reports pair them)
test_after_fit: true
