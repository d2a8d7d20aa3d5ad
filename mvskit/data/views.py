"""Choosing the source views of a sample from its ``pair.txt`` entry."""

from __future__ import annotations

import os
import random
from typing import Literal

from mvskit.io.errors import DataError
from mvskit.io.pair import ViewPair

FewSources = Literal["repeat", "skip", "error"]


def has_enough_sources(pair: ViewPair, num_views: int | None, few: FewSources) -> bool:
    """Whether the entry yields a sample: it needs one source, and ``num_views - 1`` of them
    unless ``few == "repeat"`` (official test loaders repeat the first source)."""
    if not pair.sources:
        return False
    if num_views is None or few == "repeat":
        return True
    return len(pair.sources) >= num_views - 1


def choose_views(
    pair: ViewPair,
    num_views: int | None,
    *,
    few: FewSources = "repeat",
    random_sources: bool = False,
    pair_file: str | os.PathLike[str] | None = None,
) -> list[int]:
    """``[ref, src_1, ...]`` for one sample.

    Args:
        pair: the reference and its listed sources, best first.
        num_views: views per sample including the reference; ``None`` takes every listed
            source.
        few: what to do with fewer listed sources than needed: ``"repeat"`` pads with the
            first source (official test loaders), ``"skip"`` and ``"error"`` refuse.
        random_sources: draw ``num_views - 1`` of the listed sources at random, without
            replacement (official robust training; Python's ``random``, so a training loop
            that seeds it per sample is reproducible).
    """
    sources = list(pair.sources)
    if not sources:
        raise DataError(pair_file, f"view {pair.ref} has no source views", pair.line or None)
    if num_views is None:
        return [pair.ref, *sources]
    need = num_views - 1
    if need < 1:
        raise ValueError(f"num_views must be at least 2, got {num_views}")
    if len(sources) < need:
        if few != "repeat":
            raise DataError(
                pair_file,
                f"view {pair.ref} lists {len(sources)} source views, {need} are needed "
                f"(num_views={num_views})",
                pair.line or None,
            )
        return [pair.ref, *sources, *[sources[0]] * (need - len(sources))]
    if random_sources:
        picks = random.sample(range(len(sources)), need)
        return [pair.ref, *(sources[i] for i in picks)]
    return [pair.ref, *sources[:need]]
