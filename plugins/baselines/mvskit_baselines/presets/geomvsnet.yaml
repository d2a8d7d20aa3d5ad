# GeoMVSNet in the official DTU test configuration (models/utils/opts.py defaults,
# scripts/dtu/test_dtu.sh): two FPNs (a separate one for the coarsest stage), 8/8/4/4
# inverse-depth hypotheses with half-interval windows, geometry-aware aggregation (group
# correlation 8/8/4/4, view-weight temperature 2) whose reference feature is fused with the
# image and the previous filtered depth from stage 2 on (one fusion network shared by the
# three stages), frequency filter ratios 9/4/2/1, the probability-prior regularizer (no
# prior at stage 1), winner-take-all depth; trained with PW + DDS.
name: geomvsnet
description: GeoMVSNet, official DTU configuration
model:
  num_stages: 4
  feature:
    type: baselines.geo_dual_fpn
    base_channels: 8
  sampler:
    type: mvskit.inverse_depth
    num_hypotheses: [8, 8, 4, 4]
    interval_ratio: 0.5
  aggregator:
    type: baselines.geo_aggregator
    groups: [8, 8, 4, 4]
    temperature: 2.0
    fusion: [false, true, true, true]
    filter_rho: [9.0, 4.0, 2.0, 1.0]
  regularizer:
    type: baselines.geo_reg2d
    base_channels: 8
    prior: [false, true, true, true]
  head: wta
# Training objective and the official DTU recipe (scripts/dtu/train_dtu.sh): 0.8 PW +
# 0.2 DDS per stage, stage weights 1,1,1,1; Adam lr 0.002, global batch 16, 16 epochs,
# warm-up over 500 iterations from lr/3, lr divided by 1.5 at epochs 1, 3, ..., 15; seed 1.
# The unused pyramid layers get no gradient (find_unused_parameters for DDP).
loss:
  type: baselines.geomvsnet_loss
  stage_weights: [1.0, 1.0, 1.0, 1.0]
  pw_weight: 0.8
  dds_weight: 0.2
  bins: 47
train:
  epochs: 16
  batch_size: 16
  optimizer:
    type: adam
    lr: 0.002
    betas: [0.9, 0.999]
    eps: 1.0e-08
    weight_decay: 0.0
  schedule:
    type: warmup_multistep
    milestones: [1, 3, 5, 7, 9, 11, 13, 15]
    gamma: 0.6666666666666666
    warmup_iters: 500
    warmup_factor: 0.3333333333333333
    warmup_method: linear
  seed: 1
  find_unused_parameters: true
