# Quickstart (`make demo`): DroNet's ResNet-8 (RGB) + the paper's concat fuser over 6 frames,
# fine-tuned from the zoo entry resnet8_concat6.synth2 (trained on ttc-synth@2's corridors and
# halls, shipped in zoo/) on a small synthetic world of version 3 at 64 px that also holds
# outdoor walkways. Sized for 2 CPU cores in under 10 minutes, world generation included; the
# world is cached under $TTCZOO_HOME and reused. Training from scratch: drop init_weights (on
# this world's 112 training recordings that needs far more than 10 minutes; the entry's own
# recipe is configs/zoo/resnet8_concat6.synth2.yaml).
seed_everything: 0
trainer:
  max_epochs: 5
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
  init_weights: zoo:resnet8_concat6.synth2
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      lr: 0.0005
      weight_decay: 0.05
  lr_scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 5
data:
  # Many short recordings: a model generalises from the number of distinct places and near
  # collisions (on world version 2, 160 x 20 s from scratch reached 0.62x the constant baseline).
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
  colour_jitter: 0.3
  crop_scale: 0.7
  frame_jitter_p: 0.2
  window_step: 6        # neighbouring windows are near-duplicates; every 6th keeps epochs short
  eval_window_step: 2
test_after_fit: true
