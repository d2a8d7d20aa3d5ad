# The baseline of the ICG-MVSNet paper's ablation (Table 2): MVSTER without its monocular
# branch, i.e. ICG-MVSNet with its two modules replaced by their plain counterparts. The
# feature extractor is the plain FPN (no Intra-View Fusion) and the cost aggregator is
# MVSTER's epipolar attention (group correlation 8/8/4/4, per-plane softmax view weights,
# temperature 2; no Cross-View Aggregation). Everything else is ICG-MVSNet's: inverse-depth
# sampling, reg2d with base width 8 at stage 1 and 10 after (sized from the aggregator's
# declared channels), winner-take-all depth, the cross-entropy loss and the DTU recipe, so
# that adding a module is one override:
#   Intra-View Fusion:      model.feature.type=icg.ivf_fpn
#   Cross-View Aggregation: model.aggregator={type: icg.cva, groups: [8, 8, 4, 4],
#                           temperature: 2.0, share_branches: [false, true, false, false]}
# and both give icg_mvsnet.
name: icg_baseline
description: ICG-MVSNet's ablation baseline (MVSTER without its monocular branch)
base: icg_mvsnet
model:
  feature:
    type: mvskit.fpn
    base_channels: 8
  aggregator:
    type: mvskit.group_correlation
    groups: [8, 8, 4, 4]
    temperature: 2.0
