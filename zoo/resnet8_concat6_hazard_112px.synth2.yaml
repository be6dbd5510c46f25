format_version: 3
name: resnet8_concat6_hazard_112px.synth2
description: 'As resnet8_concat6_hazard.synth2 at 112 px: ttc-synth@2 rendered at 112 px (left camera
  only, data.source.render_size 112), a 5-epoch cosine schedule, best val/mae (epoch 4)'
kind: ttcnet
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
  horizon_s: 6.0
  target_mean: 1.991051
  parameters: 737324
  calibrated_level: 0.8356883525848389
  event_threshold: 0.2944871485233307
input:
  image_size:
  - 112
  - 112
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
  path: resnet8_concat6_hazard_112px.synth2.safetensors
  sha256: 9c185a9bfb525f1f32a58ad0c4286a8eb38d2a7b440a66658dcfd4167c546ecf
  size: 2957472
  format: safetensors
trained_on:
  data: ttc-synth@2
  config: runs/resnet8_concat6_hazard_112px.synth2/version_0/config.yaml
  checkpoint: best-epoch04.ckpt
  epochs: 5
  ttczoo_version: 0.1.0
  commit: dbd16c807ff69292274de137b1bb7f58d9e2dbef-dirty
licence: MIT
citation: 'ttczoo: configs/zoo/resnet8_concat6_hazard_112px.synth2.yaml'
metrics:
  benchmark: ttc-synth@2
  split: test
  samples: 93972
  mae_s: 0.8915
  std_s: 0.9042
  baseline_mae_s: 1.4787
  buckets:
    0-1:
      mae_s: 0.4184
      samples: 35302
    1-2:
      mae_s: 1.0375
      samples: 17307
    2-3:
      mae_s: 0.7024
      samples: 13913
    3-4:
      mae_s: 0.7305
      samples: 11030
    4-5:
      mae_s: 1.557
      samples: 8836
    5-6:
      mae_s: 2.5663
      samples: 7584
  nll: 1.6859
  coverage90: 0.9505
  coverage90_calibrated: 0.9071
  concordance: 0.8055
  detection:
    auroc: 0.7982
    average_precision: 0.9085
    threshold: 0.2945
    recall: 0.9493
    precision: 0.7546
    false_alarms_per_min: 25.7034
    event_windows: 93972
    event_free_windows: 38563
    threshold_from: validation
  train_mae_s: 0.8847
  train_samples: 31600
  val_mae_s: 0.9401
  val_samples: 3099
  baselines:
    cv-oracle: 0.8497
    cv-lidar: 0.9011
    cv-box: 1.084
  held_out:
    environments:
    - walkway
    samples: 25036
    mae_s: 0.9197
    baseline_mae_s: 1.4575
