# Zoo entry resnet8_concat6_gaussian.synth: as resnet8_concat6.synth, with the gaussian head
# (mean + log-variance, Gaussian NLL): an interval with each TTC.
seed_everything: 0
trainer:
  max_epochs: 12
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet8_concat6_gaussian.synth}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet8_concat6_gaussian.synth, offline: true}
model:
  backbone: resnet8
  backbone_args:
    image_size: 64
    in_channels: 3
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: gaussian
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
