# ICG-MVSNet in the official DTU configuration (scripts/dtu/train_dtu.sh and test_dtu.sh):
# FPN with Intra-View Fusion, 8/8/4/4 inverse-depth hypotheses with half-interval windows,
# group correlation 8/8/4/4 with view-weight temperature 2, Cross-View Aggregation from
# stage 2 on (its stage-2 branches share weights), reg2d with base width 8 at stage 1 and
# 10 (= 8 + the two cross-view channels) after, winner-take-all depth.
name: icg_mvsnet
description: ICG-MVSNet, official DTU configuration
model:
  num_stages: 4
  feature:
    type: icg.ivf_fpn
    base_channels: 8
  sampler:
    type: mvskit.inverse_depth
    num_hypotheses: [8, 8, 4, 4]
    interval_ratio: 0.5
  aggregator:
    type: icg.cva
    groups: [8, 8, 4, 4]
    temperature: 2.0
    share_branches: [false, true, false, false]
  regularizer:
    type: mvskit.reg2d
    base_channels: [8, 10, 10, 10]
  head: wta
# Training objective and the official DTU recipe (train_dtu.sh): pixel-wise cross entropy
# with stage weights 1,1,1,1; Adam lr 0.002, batch 4, 15 epochs, warm-up over 500
# iterations from lr/3, lr divided by 1.5 at epochs 1, 3, 5, 7, 9, 11, 13; seed 0.
loss:
  type: icg.cross_entropy
  stage_weights: [1.0, 1.0, 1.0, 1.0]
train:
  epochs: 15
  batch_size: 4
  optimizer:
    type: adam
    lr: 0.002
    betas: [0.9, 0.999]
    eps: 1.0e-08
    weight_decay: 0.0
  schedule:
    type: warmup_multistep
    milestones: [1, 3, 5, 7, 9, 11, 13]
    gamma: 0.6666666666666666
    warmup_iters: 500
    warmup_factor: 0.3333333333333333
    warmup_method: linear
  seed: 0
