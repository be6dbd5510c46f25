# Quickstart (`make demo`): DroNet's ResNet-8 (RGB) + the paper's concat fuser over 6 frames,
# on a small synthetic near-collision world at 64 px. Sized for 2 CPU cores in under 10 minutes,
# world generation included; the world is cached under $TTCZOO_HOME and reused.
seed_everything: 0
trainer:
  max_epochs: 10
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: quickstart}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: quickstart, offline: true}
model:
  backbone: resnet8
  backbone_args:
    image_size: 64
    in_channels: 3
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: regression
  head_args:
    hidden_features: 256
    dropout: 0.5
  num_frames: 6
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      lr: 0.002
      weight_decay: 0.05
  lr_scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 10
data:
  # Many short recordings: the model generalises from the number of distinct hallways and
  # near collisions (40 x 30 s overfitted; 100 x 20 s, 8 epochs: 0.76x the constant baseline;
  # 160 x 20 s, 10 epochs: 0.62x on world version 2, this config as it stands).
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
  flip_p: 0.5
  stereo: true
  window_step: 4        # neighbouring windows are near-duplicates; every 4th keeps epochs short
  eval_window_step: 2
test_after_fit: true
