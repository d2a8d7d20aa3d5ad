# Table 3 of the ICG-MVSNet paper: how many cross-view channels Cross-View Aggregation
# takes from the previous stage's cost volume (Num_c, icg.cva coarse_channels) and from
# this stage's (Num_f, fine_channels), in the paper's rows. The base is the official
# model, (1, 1). The regularizer after the aggregator is sized from the channels it
# declares (G + Num_c + Num_f). (0, 0) is plain group correlation, the network without
# Cross-View Aggregation. The official model's second stage uses its coarse branch for
# the fine volume too (share_branches); that needs two branches of the same width, so the
# rows with unequal counts use separate branches at every stage.
# Short training (the set: overrides) for a quick run on a few CPU cores.
name: icg_table3
description: "ICG-MVSNet Table 3: cross-view channels from the previous (Num_c) and the current stage (Num_f)"
base: icg_mvsnet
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
  c0_f0: [model.aggregator.coarse_channels=0, model.aggregator.fine_channels=0, model.aggregator.share_branches=false]
  c0_f1: [model.aggregator.coarse_channels=0, model.aggregator.fine_channels=1, model.aggregator.share_branches=false]
  c1_f0: [model.aggregator.coarse_channels=1, model.aggregator.fine_channels=0, model.aggregator.share_branches=false]
  c1_f1: []
  c2_f2: [model.aggregator.coarse_channels=2, model.aggregator.fine_channels=2]
  c3_f3: [model.aggregator.coarse_channels=3, model.aggregator.fine_channels=3]
  c4_f4: [model.aggregator.coarse_channels=4, model.aggregator.fine_channels=4]
seeds: [0, 1, 2]
fuser: {type: mvskit.dynamic_dtu, conf: 0.35}
bench: {repeats: 3}
