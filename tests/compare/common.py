"""What the comparison tests share."""

from __future__ import annotations

#: Overrides of a comparison that trains two steps: enough to exercise every stage of a run.
TINY = [
    "train.epochs=100",
    "train.max_steps=2",
    "train.batch_size=1",
    "train.schedule.warmup_iters=1",
    "train.schedule.milestones=[]",
    "train.checkpoint_every=0",
    "train.log_every=1",
    "train.deterministic=true",
]
