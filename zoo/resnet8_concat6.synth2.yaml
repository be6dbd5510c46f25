format_version: 3
name: resnet8_concat6.synth2
description: 'DroNet''s ResNet-8 (RGB, from scratch) + the paper''s concat fuser over 6 frames at 64 px:
  the quickstart recipe with colour jitter, consistent crops and frame jitter on ttc-synth@2''s training
  split (world version 3), early stopping on val/mae'
kind: ttcnet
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
  horizon_s: 6.0
  target_mean: 1.990888
  parameters: 427249
input:
  image_size:
  - 64
  - 64
  fps: 10.0
  frame_stride: 1
  channels: 3
  channel_order: rgb
  mean:
  - 0.0
  - 0.0
  - 0.0
  std:
  - 1.0
  - 1.0
  - 1.0
file:
  path: resnet8_concat6.synth2.safetensors
  sha256: 7e66ea2651c3ac2cb9a00bd2d20264c176b243e13ea18f313295595cd755f67d
  size: 1717072
  format: safetensors
trained_on:
  data: ttc-synth@2
  config: runs/resnet8_concat6.synth2/version_0/config.yaml
  checkpoint: best-epoch04.ckpt
  epochs: 5
  ttczoo_version: 0.1.0
  commit: 050a121d0155ac3a5bf6f4caeaf3a8943e8ef3ba-dirty
licence: MIT
citation: 'ttczoo: configs/zoo/resnet8_concat6.synth2.yaml'
metrics:
  benchmark: ttc-synth@2
  split: test
  samples: 93972
  mae_s: 0.9598
  std_s: 0.8702
  baseline_mae_s: 1.4787
  buckets:
    0-1:
      mae_s: 0.5829
      samples: 35302
    1-2:
      mae_s: 0.8627
      samples: 17307
    2-3:
      mae_s: 0.5836
      samples: 13913
    3-4:
      mae_s: 0.8594
      samples: 11030
    4-5:
      mae_s: 1.7837
      samples: 8836
    5-6:
      mae_s: 2.8123
      samples: 7584
  train_mae_s: 0.9497
  train_samples: 32189
  val_mae_s: 0.9997
  val_samples: 3149
  baselines:
    cv-oracle: 0.8497
    cv-lidar: 0.9223
    cv-box: 1.1654
  held_out:
    environments:
    - walkway
    samples: 25036
    mae_s: 1.0794
    baseline_mae_s: 1.4575
