# The classic, non-attention reference point in the same four-stage cascade: the plain
# FPN, CasMVSNet-style hypotheses uniform in depth (48/32/8/8, refinement windows of
# +-8 and +-2 previous spacings), the MVSNet variance cost volume, the 3D U-Net
# regularizer (base width 8, strides 2 along D too), soft-argmax depth and the smooth-L1
# depth loss with CasMVSNet's increasing stage weights.
name: casmvsnet_variance
description: variance cost volume and 3D U-Net (MVSNet/CasMVSNet style) in a 4-stage cascade
model:
  num_stages: 4
  feature:
    type: mvskit.fpn
    base_channels: 8
  sampler:
    type: mvskit.linear_depth
    num_hypotheses: [48, 32, 8, 8]
    interval_ratio: [8.0, 8.0, 2.0, 2.0]
  aggregator:
    type: baselines.variance
  regularizer:
    type: baselines.unet3d
    base_channels: 8
  head: soft_argmax
loss:
  type: baselines.smooth_l1
  stage_weights: [0.5, 1.0, 2.0, 2.0]
# CasMVSNet's DTU recipe: Adam lr 0.001, global batch 16, 16 epochs, warm-up over 500
# iterations from lr/3, lr halved at epochs 10, 12 and 14; seed 1.
train:
  epochs: 16
  batch_size: 16
  optimizer:
    type: adam
    lr: 0.001
    betas: [0.9, 0.999]
    eps: 1.0e-08
    weight_decay: 0.0
  schedule:
    type: warmup_multistep
    milestones: [10, 12, 14]
    gamma: 0.5
    warmup_iters: 500
    warmup_factor: 0.3333333333333333
    warmup_method: linear
  seed: 1
