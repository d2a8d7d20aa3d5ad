"""MVSTER-style baseline: the Sinkhorn optimal-transport loss and the official-checkpoint
converter (the network itself is core's FPN, group correlation, inverse-depth sampler and
reg2d, assembled by the ``mvster`` preset)."""
