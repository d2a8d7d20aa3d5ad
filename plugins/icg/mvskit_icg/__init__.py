"""ICG-MVSNet components for mvskit."""
