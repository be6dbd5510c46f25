# Zoo entry resnet8_concat6_hazard.synth: resnet8_concat6.synth's recipe (ResNet-8 + concat over
# 6 frames, 64 px, flips, the right stereo camera, AdamW, 12 cosine epochs, best val/mae) with
# the time-to-event head: a discrete hazard over the 60 steps of 0.1 s, trained by the censored
# likelihood on every window of ttc-synth@1's training split (event, event-free and censored).
# Those are 1.9x the event windows alone, so each epoch draws a random 175 of the shuffled
# batches: the regression entry's 175 batches an epoch, the same training budget.
seed_everything: 0
trainer:
  max_epochs: 12
  limit_train_batches: 175   # a fresh random 175 of the shuffled batches every epoch
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: resnet8_concat6_hazard.synth}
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
    init_args: {name: ttc-synth@1}
  batch_size: 32
  num_workers: 2
  flip_p: 0.5
  stereo: true
  event_free_windows: true   # windows where nobody comes near teach the head "nobody"
  window_step: 8        # neighbouring windows are near-duplicates; every 8th keeps epochs short
  eval_window_step: 4   # validation only: the benchmark's test split always scores every window
test_after_fit: true
