"""The classic, non-attention baseline: MVSNet/CasMVSNet-style variance cost volume, 3D
U-Net regularizer and smooth-L1 depth loss."""
