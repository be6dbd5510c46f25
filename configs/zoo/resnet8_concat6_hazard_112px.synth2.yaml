# Zoo entry resnet8_concat6_hazard_112px.synth2: resnet8_concat6_hazard.synth2's recipe at 112 px
# instead of 64 (3x the pixels), on the same recordings, labels and windows of ttc-synth@2
# rendered at 112 px (data.source.render_size; the left camera only: 15 GB, generated on first
# use), so there are no stereo pairs to draw and an epoch is every training window of the left
# camera, 867 batches of 32 (the 64 px recipe draws 1,050 batches from twice as many). The same
# augmentation and weight decay; a 5-epoch cosine schedule, because an epoch costs ~3x as much as
# at 64 px on a CPU.
seed_everything: 0
trainer:
  max_epochs: 5
  accelerator: auto
  devices: 1
  log_every_n_steps: 50
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args: {monitor: val/mae, mode: min, patience: 3, check_on_train_epoch_end: false}
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet8_concat6_hazard_112px.synth2}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet8_concat6_hazard_112px.synth2, offline: true}
model:
  backbone: resnet8
  backbone_args:
    image_size: 112
    in_channels: 3
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: hazard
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
      T_max: 5
data:
  source:               # fixed world and split (ttczoo/world/benchmark.py); test scores every window
    class_path: Benchmark
    init_args: {name: ttc-synth@2, render_size: 112}
  batch_size: 32
  num_workers: 2
  flip_p: 0.5
  colour_jitter: 0.3
  crop_scale: 0.7
  frame_jitter_p: 0.2
  stereo: false        # the 112 px rendering holds the left camera only
  event_free_windows: true   # windows where nobody comes near teach the head "nobody"
  window_step: 8        # neighbouring windows are near-duplicates; every 8th keeps epochs short
  eval_window_step: 4   # validation only: the benchmark's test split always scores every window
test_after_fit: true
