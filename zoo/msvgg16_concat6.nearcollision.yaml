format_version: 3
name: msvgg16_concat6.nearcollision
description: 'The paper''s multi-stream VGG-16 (shared weights) over 6 frames, trained on the near-collision
  dataset (paper: MAE 0.753 s); import the authors'' checkpoint'
kind: ttcnet
model:
  backbone: vgg16
  backbone_args:
    image_size: 224
  fuser: concat
  fuser_args: {}
  head: regression
  head_args: {}
  num_frames: 6
  target_mean: 2.98
  horizon_s: 6.0
  parameters: 24426321
input:
  image_size:
  - 224
  - 224
  fps: 10.0
  frame_stride: 1
  channels: 3
  channel_order: rgb
  mean:
  - 0.485
  - 0.456
  - 0.406
  std:
  - 0.229
  - 0.224
  - 0.225
file:
  sha256: null
  size: null
  format: safetensors
  import:
    converter: nearcollision
    mean: 2.98
    source: https://github.com/aashi7/NearCollision (the authors' release; README, 'Demo')
trained_on:
  data: near-collision dataset (Manglik et al. 2019), 6ImageTrain.h5
licence: authors' terms, not redistributed
citation: 'Manglik, Weng, Ohn-Bar, Kitani. Forecasting Time-to-Collision from Monocular Video: Feasibility,
  Dataset, and Challenges. IROS 2019. arXiv:1903.09102'
