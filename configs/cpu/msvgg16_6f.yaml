# Table II on this CPU, row "multi-stream VGG-16, 6 frames" (the paper's best): VGG-16 with shared
# weights over 6 frames at 32 px, from scratch, the concat fuser and the regression head; 3 epochs
# of ~2,100 clips (~6 minutes each on 2 cores). A CPU-sized stand-in for configs/paper/msvgg6.yaml.
seed_everything: 0
trainer:
  max_epochs: 3
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: runs/cpu, name: msvgg16_6f}
model:
  backbone: vgg16
  backbone_args:
    image_size: 32
    pretrained: null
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
      lr: 0.0001
      weight_decay: 0.05
  lr_scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 3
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
