format_version: 3
name: resnet8_concat6.synth
description: 'DroNet''s ResNet-8 (RGB, from scratch) + the paper''s concat fuser over 6 frames at 64 px:
  the quickstart recipe on ttc-synth@1''s training split (world version 2), 12 epochs, best val/mae'
kind: ttcnet
model:
  backbone: resnet8
  backbone_args:
    in_channels: 3
    image_size: 64
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: regression
  head_args:
    hidden_features: 256
    dropout: 0.5
  num_frames: 6
  target_mean: 2.723508
  horizon_s: 6.0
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
  path: resnet8_concat6.synth.safetensors
  sha256: c47bae9206d7659260a13e904433622c22d472f0170ac4669b6186bb77a2b571
  size: 1717088
  format: safetensors
trained_on:
  data: ttc-synth@1
  config: configs/zoo/resnet8_concat6.synth.yaml
  checkpoint: best-epoch11.ckpt
  epochs: 12
  ttczoo_version: 0.1.0
  commit: 8d7f50a03d19b45382b1a939bd8f046497fe3a4a-dirty
licence: MIT
citation: 'ttczoo: configs/zoo/resnet8_concat6.synth.yaml'
metrics:
  benchmark: ttc-synth@1
  split: test
  samples: 35232
  mae_s: 0.7998
  std_s: 0.7437
  baseline_mae_s: 1.6329
  buckets:
    0-1:
      mae_s: 0.2992
      samples: 8407
    1-2:
      mae_s: 0.8149
      samples: 5260
    2-3:
      mae_s: 0.9619
      samples: 5260
    3-4:
      mae_s: 0.8427
      samples: 5260
    4-5:
      mae_s: 0.7621
      samples: 5260
    5-6:
      mae_s: 1.3614
      samples: 5785
