format_version: 3
name: resnet8_concat6_hazard.synth2
description: 'As resnet8_concat6.synth2 with the hazard head (time to event: P(near collision within 6
  s) and the TTC given one), trained on every window of ttc-synth@2''s training split, event-free and
  censored ones too; stopped by hand after epoch 8 of 12, best val/mae (epoch 7)'
kind: ttcnet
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
  horizon_s: 6.0
  target_mean: 1.990888
  parameters: 442412
  calibrated_level: 0.8372992277145386
  event_threshold: 0.3512699007987976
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
  path: resnet8_concat6_hazard.synth2.safetensors
  sha256: b5ca1e9279ba8baa3f16770385c8ca8d616cfb695d3f32e9e51f6a8efa5ae18c
  size: 1777816
  format: safetensors
trained_on:
  data: ttc-synth@2
  config: runs/resnet8_concat6_hazard.synth2/version_0/config.yaml
  checkpoint: best-epoch07.ckpt
  epochs: 8
  ttczoo_version: 0.1.0
  commit: 46a8fb9cf985c3f6f85187ce3d1730186cf9a180-dirty
licence: MIT
citation: 'ttczoo: configs/zoo/resnet8_concat6_hazard.synth2.yaml'
metrics:
  benchmark: ttc-synth@2
  split: test
  samples: 93972
  mae_s: 0.9002
  std_s: 0.9422
  baseline_mae_s: 1.4787
  buckets:
    0-1:
      mae_s: 0.3733
      samples: 35302
    1-2:
      mae_s: 1.0087
      samples: 17307
    2-3:
      mae_s: 0.7918
      samples: 13913
    3-4:
      mae_s: 0.8134
      samples: 11030
    4-5:
      mae_s: 1.5874
      samples: 8836
    5-6:
      mae_s: 2.6299
      samples: 7584
  nll: 1.6303
  coverage90: 0.9459
  coverage90_calibrated: 0.9065
  concordance: 0.7948
  detection:
    auroc: 0.7835
    average_precision: 0.903
    threshold: 0.3513
    recall: 0.9383
    precision: 0.7519
    false_alarms_per_min: 30.2777
    event_windows: 93972
    event_free_windows: 38563
    threshold_from: validation
  train_mae_s: 0.8983
  train_samples: 32189
  val_mae_s: 0.9605
  val_samples: 3149
  baselines:
    cv-oracle: 0.8497
    cv-lidar: 0.9223
    cv-box: 1.1654
  held_out:
    environments:
    - walkway
    samples: 25036
    mae_s: 1.2222
    baseline_mae_s: 1.4575
