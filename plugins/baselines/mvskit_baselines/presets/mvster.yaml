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
