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
