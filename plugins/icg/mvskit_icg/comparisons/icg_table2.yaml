# Table 2 of the ICG-MVSNet paper: what each of its two modules adds to the baseline.
# The base (preset icg_baseline) is MVSTER without its monocular branch in ICG-MVSNet's
# recipe; each module is one override that swaps it in with ICG-MVSNet's settings, and the
# last variant, with both, resolves to the icg_mvsnet preset. Every variant keeps the same
# sampler, regularizer widths (8/10/10/10), loss, data order and training schedule.
# Short training (the set: overrides) for a quick run on a few CPU cores.
name: icg_table2
description: "ICG-MVSNet Table 2: baseline (MVSTER without the monocular branch), + Intra-View Fusion, + Cross-View Aggregation, both"
base: icg_baseline
set:
  - train.epochs=1000
  - train.max_steps=100
  - train.batch_size=2
  - train.optimizer.lr=0.002
  - train.schedule.warmup_iters=10
  - train.schedule.milestones=[]
  - train.deterministic=true
  - train.checkpoint_every=0
  - train.log_every=5
  - train.validate_every=0
variants:
  baseline: []
  with_ivf: [model.feature.type=icg.ivf_fpn]
  with_cva:
    - "model.aggregator={type: icg.cva, groups: [8, 8, 4, 4], temperature: 2.0, share_branches: [false, true, false, false]}"
  icg_mvsnet:
    - model.feature.type=icg.ivf_fpn
    - "model.aggregator={type: icg.cva, groups: [8, 8, 4, 4], temperature: 2.0, share_branches: [false, true, false, false]}"
seeds: [0, 1, 2]
# the DTU dynamic fusion, with a confidence threshold for 4-plane stages trained briefly
fuser: {type: mvskit.dynamic_dtu, conf: 0.35}
bench: {repeats: 3}
