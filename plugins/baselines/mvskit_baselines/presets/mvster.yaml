# MVSTER without its monocular branch, in the official DTU test configuration
# (scripts/test_dtu.sh: --group_cor --attn_temp 2 --inverse_depth): plain FPN, 8/8/4/4
# inverse-depth hypotheses with half-interval windows, epipolar attention (group
# correlation 8/8/4/4, per-plane softmax view weights with temperature 2), reg2d with base
# width 8, winner-take-all depth, trained with the Sinkhorn optimal-transport loss.
name: mvster
description: MVSTER (no monocular branch), official DTU configuration
model:
  num_stages: 4
  feature:
    type: mvskit.fpn
    base_channels: 8
  sampler:
    type: mvskit.inverse_depth
    num_hypotheses: [8, 8, 4, 4]
    interval_ratio: 0.5
  aggregator:
    type: mvskit.group_correlation
    groups: [8, 8, 4, 4]
    temperature: 2.0
  regularizer:
    type: mvskit.reg2d
    base_channels: 8
  head: wta
# Training objective and the official DTU recipe (scripts/train_dtu.sh, train_mvs4.py):
# Sinkhorn optimal transport, 10 iterations, eps 1, stage weights 1,1,1,1 (the monocular
# L1 term has weight 0 there); Adam lr 0.001, global batch 8, 10 epochs, warm-up over 500
# iterations from lr/3, lr halved at epochs 6, 8 and 9; seed 1.
loss:
  type: baselines.mvster_ot
  stage_weights: [1.0, 1.0, 1.0, 1.0]
  iterations: 10
  epsilon: 1.0
train:
  epochs: 10
  batch_size: 8
  optimizer:
    type: adam
    lr: 0.001
    betas: [0.9, 0.999]
    eps: 1.0e-08
    weight_decay: 0.0
  schedule:
    type: warmup_multistep
    milestones: [6, 8, 9]
    gamma: 0.5
    warmup_iters: 500
    warmup_factor: 0.3333333333333333
    warmup_method: linear
  seed: 1
