# Zoo entry resnet8_concat6.synth: the quickstart recipe (DroNet's ResNet-8, RGB, + the paper's
# concat fuser over 6 frames) on the ttc-synth benchmark's training split (210 recordings).
seed_everything: 0
trainer:
  max_epochs: 12
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet8_concat6.synth}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet8_concat6.synth, offline: true}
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
      T_max: 12
data:
  source:               # fixed world and split (ttczoo/world/benchmark.py); test scores every window
    class_path: Benchmark
    init_args: {name: ttc-synth@1}
  batch_size: 32
  num_workers: 2
  flip_p: 0.5
  stereo: true
  window_step: 8        # neighbouring windows are near-duplicates; every 8th keeps epochs short
  eval_window_step: 4   # validation only: the benchmark's test split always scores every window
test_after_fit: true
