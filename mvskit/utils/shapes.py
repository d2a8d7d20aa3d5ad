"""Shape checks that say what was expected and what arrived.

A pattern is a tuple of ints (fixed sizes) and strings (symbols). Symbols are bound on
first use inside one :class:`ShapeChecker`, so ``B`` must agree across every tensor checked
with the same checker.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

Pattern = Sequence[int | str]


class ShapeError(ValueError):
    """A tensor's shape does not match its documented contract."""


def _fmt(pattern: Pattern) -> str:
    return "(" + ", ".join(str(p) for p in pattern) + ")"


class ShapeChecker:
    """Binds shape symbols across several tensors.

    >>> chk = ShapeChecker()
    >>> chk.check(torch.zeros(2, 3), "a", ("B", 3))
    >>> chk["B"]
    2
    """

    def __init__(self, **bound: int) -> None:
        self.bound: dict[str, int] = dict(bound)

    def __getitem__(self, symbol: str) -> int:
        return self.bound[symbol]

    def check(self, tensor: torch.Tensor, name: str, pattern: Pattern) -> None:
        if not isinstance(tensor, torch.Tensor):
            raise TypeError(
                f"{name}: expected a torch.Tensor of shape {_fmt(pattern)}, "
                f"got {type(tensor).__name__}"
            )
        shape = tuple(tensor.shape)
        if len(shape) != len(pattern):
            raise ShapeError(
                f"{name}: expected shape {_fmt(pattern)} ({len(pattern)} dims), got {shape}"
            )
        pending: dict[str, int] = {}
        for axis, (want, got) in enumerate(zip(pattern, shape)):
            if isinstance(want, int):
                if want != got:
                    raise ShapeError(
                        f"{name}: expected shape {_fmt(pattern)}, got {shape} "
                        f"(axis {axis} must be {want})"
                    )
                continue
            have = self.bound.get(want, pending.get(want))
            if have is None:
                pending[want] = got
            elif have != got:
                raise ShapeError(
                    f"{name}: expected shape {_fmt(pattern)} with {want}={have}, got {shape}"
                )
        self.bound.update(pending)


def check_shape(tensor: torch.Tensor, name: str, pattern: Pattern, **bound: int) -> ShapeChecker:
    """Checks one tensor; returns the checker so more tensors can be checked against it."""
    chk = ShapeChecker(**bound)
    chk.check(tensor, name, pattern)
    return chk
