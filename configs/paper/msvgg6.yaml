# Manglik et al. (IROS 2019), row "multi-stream VGG-16, 6 frames", the paper's best model:
# MAE 0.753 ± 0.687 s on the near-collision dataset (DESIGN.md §1); by horizon bucket 0-1 s 0.603,
# 1-2 0.645, 2-3 0.755, 3-4 0.719, 4-5 0.950, 5-6 1.837. VGG-16 with shared weights over 6 frames,
# the concat fuser (3x3 conv 512 -> 16 per frame, flattened, oldest first: 16x7x7x6 = 4704) and
# the regression head; SGD lr 0.001, batch 24, 224 px, ImageNet normalisation (done by the
# backbone), flips and stereo pairs. Meant for a GPU. Starts from ImageNet/VOC VGG-16 weights when
# you point model.backbone_args.pretrained at a local torchvision vgg16 state dict.
# This is the canonical copy; configs/msvgg6.yaml holds the same settings (a test keeps them equal).
# Frame sweep (Table I): --model.num_frames K for K = 1 ... 9 (the data follows; the concat
# fuser and the head widen with K).
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  precision: 32-true
  log_every_n_steps: 50
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs, name: msvgg6}
    - class_path: lightning.pytorch.loggers.WandbLogger
      init_args: {save_dir: runs, project: ttczoo, name: msvgg6, offline: true}
model:
  backbone: vgg16
  backbone_args:
    image_size: 224
    pretrained: null
  fuser: concat
  fuser_args:
    reduced_channels: 16
  head: regression
  head_args:
    hidden_features: 2048
    dropout: 0.5
  num_frames: 6
  optimizer:
    class_path: torch.optim.SGD
    init_args:
      lr: 0.001
data:
  source:
    class_path: SyntheticWorld
    init_args:
      seed: 0
      num_recordings: 120
      duration_s: 30.0
      image_size: 224
      stereo: true
  batch_size: 24
  num_workers: 4
  flip_p: 0.5
  stereo: true
test_after_fit: true
