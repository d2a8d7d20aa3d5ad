"""Per-stage loss weights given as one value or one value per stage."""

from __future__ import annotations


def stage_weights(weights: list[float] | float, num_stages: int, owner: str) -> list[float]:
    """``weights`` expanded to ``num_stages`` floats; a list must have that length."""
    if isinstance(weights, list):
        if len(weights) != num_stages:
            raise ValueError(
                f"{owner}: stage_weights has {len(weights)} values for a network with "
                f"{num_stages} stages ({weights!r})"
            )
        return [float(w) for w in weights]
    return [float(weights)] * num_stages
