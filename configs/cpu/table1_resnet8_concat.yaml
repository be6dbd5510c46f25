# Table I on this CPU: the quickstart's architecture (DroNet's ResNet-8, RGB, 64 px, concat fuser,
# regression head) for a frame sweep, e.g. 1-9 frames x 3 seeds:
#   python -m ttczoo sweep --config configs/cpu/table1_resnet8_concat.yaml \
#       --grid model.num_frames=1,2,3,4,5,6,7,8,9 --seeds 0,1,2 --out runs/table1
# The backbone starts from the zoo entry resnet8_concat6.synth2's ResNet-8 (trained on ttc-synth@2,
# another world version), the fuser and head from scratch (they widen with the frames), as the
# paper starts VGG-16 from ImageNet. 2 epochs of ~2,100 clips: about 2 minutes a run on 2 cores.
seed_everything: 0
trainer:
  max_epochs: 2
  accelerator: auto
  devices: 1
  log_every_n_steps: 20
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: runs/cpu, name: table1_resnet8_concat}
model:
  backbone: resnet8
  backbone_args:
    image_size: 64
    in_channels: 3
    pretrained: zoo:resnet8_concat6.synth2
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
      lr: 0.0005
      weight_decay: 0.05
  lr_scheduler:
    class_path: torch.optim.lr_scheduler.CosineAnnealingLR
    init_args:
      T_max: 2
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
