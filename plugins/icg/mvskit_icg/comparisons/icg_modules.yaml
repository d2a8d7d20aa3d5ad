# ICG-MVSNet's two modules against their plain counterparts, trained from scratch under
# identical conditions: the full model, without Intra-View Fusion (plain FPN), and
# without Cross-View Aggregation (plain group-correlation view aggregation). A changed type
# drops the old component's settings, so the plain aggregator is given ICG's groups again.
name: icg_modules
description: ICG-MVSNet's Intra-View Fusion and Cross-View Aggregation, each swapped for its plain counterpart
base: icg_mvsnet
set:
  - train.epochs=1000
  - train.max_steps=200
  - train.batch_size=2
  - train.schedule.warmup_iters=20
  - train.schedule.milestones=[]
  - train.deterministic=true
  - train.checkpoint_every=0
  - train.log_every=5
  - train.validate_every=0
variants:
  icg: []
  without_ivf: [model.feature.type=mvskit.fpn]
  without_cva: [model.aggregator.type=mvskit.group_correlation, "model.aggregator.groups=[8,8,4,4]"]
seeds: [0]
# the DTU dynamic fusion, with a confidence threshold for 4-plane stages trained briefly
fuser: {type: mvskit.dynamic_dtu, conf: 0.35}
bench: {repeats: 3}
