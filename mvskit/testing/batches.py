"""Batch independence of plain functions: each sample's result equals that sample alone.

:func:`assert_samples_independent` runs a function on a batch, on each sample alone and
on the batch in reverse order, and checks that every sample's result is the same in all
three, so a computation that reads one sample's cameras, range or data for another
sample fails whichever sample it reads from.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor


def _explain(what: str) -> Callable[[str], str]:
    """An ``assert_close`` message: ``what``, then the comparison's own report."""
    return lambda report: f"{what}\n{report}"


def _take(value: Any, idx: Tensor) -> Any:
    if isinstance(value, Tensor):
        return value[idx]
    if isinstance(value, tuple | list):
        return type(value)(_take(v, idx) for v in value)
    return value


def _flat(value: Any) -> list[Tensor]:
    if isinstance(value, Tensor):
        return [value]
    if isinstance(value, tuple | list):
        return [t for v in value for t in _flat(v)]
    raise TypeError(f"expected tensors or tuples of tensors, got {type(value).__name__}")


def assert_samples_independent(
    fn: Callable[..., Any],
    args: Sequence[Any],
    *,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> Any:
    """Checks that ``fn(*args)`` treats the samples of a batch independently.

    Args:
        fn: returns a tensor or a tuple of tensors, each with the batch as dimension 0.
        args: tensors with the batch as dimension 0 (other values are passed unchanged).

    Returns:
        ``fn(*args)``.
    """
    B = next(a.shape[0] for a in args if isinstance(a, Tensor))
    if B < 2:
        raise ValueError("batch independence needs a batch of at least two samples")
    result = fn(*args)
    whole = _flat(result)
    reverse = torch.arange(B - 1, -1, -1)
    flipped = _flat(fn(*(_take(a, reverse) for a in args)))
    for b in range(B):
        alone = _flat(fn(*(_take(a, torch.tensor([b])) for a in args)))
        for k, (w, f, a) in enumerate(zip(whole, flipped, alone)):
            torch.testing.assert_close(
                w[b : b + 1],
                a,
                rtol=rtol,
                atol=atol,
                msg=_explain(f"output {k} of sample {b} depends on the other samples of the batch"),
            )
            r = B - 1 - b
            torch.testing.assert_close(
                f[r : r + 1],
                a,
                rtol=rtol,
                atol=atol,
                msg=_explain(f"output {k} of sample {b} depends on its position in the batch"),
            )
    return result
