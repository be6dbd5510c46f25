# Zoo entry resnet8_concat6_hazard.synth2: resnet8_concat6.synth2's recipe (ResNet-8 + concat over
# 6 frames, 64 px, the same augmentation, weight decay, schedule and early stopping on val/mae)
# with the time-to-event head: a discrete hazard over the 60 steps of 0.1 s, trained by the
# censored likelihood on every window of ttc-synth@2's training split (event, event-free and
# censored), so it says whether a near collision is coming within 6 s as well as when. Those
# windows are ~1.8x as many as the event windows alone, so each epoch draws 1,050 batches of
# them at random: the regression entry's 1,049 batches an epoch, the same training budget.
seed_everything: 0
trainer:
  max_epochs: 12
  limit_train_batches: 1050   # a fresh random 1,050 of the shuffled batches every epoch
  accelerator: auto
  devices: 1
  log_every_n_steps: 50
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args: {monitor: val/mae, mode: min, patience: 3, check_on_train_epoch_end: false}
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet8_concat6_hazard.synth2}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: resnet8_concat6_hazard.synth2, offline: true}
model:
  backbone: resnet8
  backbone_args:
    image_size: 64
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
      T_max: 12
data:
  source:               # fixed world and split (ttczoo/world/benchmark.py); test scores every window
    class_path: Benchmark
    init_args: {name: ttc-synth@2}
  batch_size: 32
  num_workers: 2
  flip_p: 0.5
  colour_jitter: 0.3
  crop_scale: 0.7
  frame_jitter_p: 0.2
  stereo: true
  event_free_windows: true   # windows where nobody comes near teach the head "nobody"
  window_step: 8        # neighbouring windows are near-duplicates; every 8th keeps epochs short
  eval_window_step: 4   # validation only: the benchmark's test split always scores every window
test_after_fit: true
