format_version: 3
name: vgg16_voc.nearcollision
description: 'VGG-16 features fine-tuned on PASCAL VOC by the authors, the paper''s stream initialisation
  (vgg16 with pretrained: zoo:vgg16_voc.nearcollision)'
kind: backbone
model:
  backbone: vgg16
  backbone_args:
    image_size: 224
  parameters: 14714688
input:
  image_size:
  - 224
  - 224
  fps: null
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
    source: https://github.com/aashi7/NearCollision (the authors' release; README, 'Demo')
trained_on:
  data: ImageNet, then PASCAL VOC (20 classes)
licence: authors' terms, not redistributed
citation: 'Manglik, Weng, Ohn-Bar, Kitani. Forecasting Time-to-Collision from Monocular Video: Feasibility,
  Dataset, and Challenges. IROS 2019. arXiv:1903.09102'
