format_version: 3
name: resnet8_concat6_gaussian.synth
description: 'As resnet8_concat6.synth with the gaussian head (mean + variance, NLL): a TTC and its uncertainty;
  12 epochs on ttc-synth@1''s training split (world version 2), best val/mae'
kind: ttcnet
model:
  backbone: resnet8
  backbone_args:
    in_channels: 3
    image_size: 64
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: gaussian
  head_args:
    hidden_features: 256
    dropout: 0.5
  num_frames: 6
  target_mean: 2.723508
  horizon_s: 6.0
  parameters: 427506
  calibrated_level: 0.949129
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
  path: resnet8_concat6_gaussian.synth.safetensors
  sha256: 9e6f7a539c4e9fcbb4410340c6eb91d831827c4eec4ea6a7a08d2ff2b3d62a1b
  size: 1718124
  format: safetensors
trained_on:
  data: ttc-synth@1
  config: configs/zoo/resnet8_concat6_gaussian.synth.yaml
  checkpoint: best-epoch08.ckpt
  epochs: 9
  ttczoo_version: 0.1.0
  commit: 8d7f50a03d19b45382b1a939bd8f046497fe3a4a-dirty
licence: MIT
citation: 'ttczoo: configs/zoo/resnet8_concat6_gaussian.synth.yaml'
metrics:
  benchmark: ttc-synth@1
  split: test
  samples: 35232
  mae_s: 0.8868
  std_s: 0.7732
  baseline_mae_s: 1.6329
  buckets:
    0-1:
      mae_s: 0.4637
      samples: 8407
    1-2:
      mae_s: 1.0346
      samples: 5260
    2-3:
      mae_s: 1.0749
      samples: 5260
    3-4:
      mae_s: 0.8022
      samples: 5260
    4-5:
      mae_s: 0.7495
      samples: 5260
    5-6:
      mae_s: 1.3982
      samples: 5785
  nll: 1.5795
  coverage90: 0.847
  coverage90_calibrated: 0.9068
  concordance: 0.8018
