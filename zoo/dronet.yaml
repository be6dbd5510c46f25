format_version: 3
name: dronet
description: 'DroNet''s ResNet-8 with steering and collision outputs (gray 200 px frames); as a TTC backbone:
  resnet8 with pretrained: zoo:dronet'
kind: dronet
model:
  backbone: resnet8
  backbone_args:
    in_channels: 1
    image_size: 200
  outputs:
  - steering
  - collision_probability
  parameters: 320930
input:
  image_size:
  - 200
  - 200
  fps: null
  frame_stride: 1
  channels: 1
  channel_order: gray
  mean:
  - 0.0
  std:
  - 1.0
file:
  path: dronet.safetensors
  sha256: 12a1abfadf1a7b2dae26ac0480e8c8e5f7914c5c399b32b445595a72bbe41377
  size: 1291512
  format: safetensors
trained_on:
  data: Udacity driving + the authors' bicycle collision data
  source: model_weights.h5, converted by ttczoo.convert.dronet
  ttczoo_version: 0.1.0
licence: MIT (zoo/LICENSE.dronet)
citation: 'Loquercio, Maqueda, del-Blanco, Scaramuzza. DroNet: Learning to Fly by Driving. IEEE RA-L 2018'
