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
