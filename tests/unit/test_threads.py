"""``mvskit.utils.threads.split_range``: the parts of a range on several threads."""

from __future__ import annotations

import threading

import pytest

from mvskit.utils.threads import split_range


@pytest.mark.parametrize(
    ("total", "threads", "parts"),
    [
        (10, 1, [(0, 10)]),
        (10, 3, [(0, 3), (3, 6), (6, 10)]),
        (2, 4, [(0, 1), (1, 2)]),
        (0, 2, []),
    ],
)
def test_the_parts_cover_the_range_once(total: int, threads: int, parts: list) -> None:
    seen: list[tuple[int, int]] = []
    lock = threading.Lock()

    def fn(a: int, b: int) -> None:
        with lock:
            seen.append((a, b))

    split_range(fn, total, threads)
    assert sorted(seen) == parts


def test_one_thread_runs_on_the_caller_and_errors_reach_it() -> None:
    caller = threading.get_ident()
    ran: list[int] = []
    split_range(lambda a, b: ran.append(threading.get_ident()), 5, 1)
    assert ran == [caller]

    def fail(a: int, b: int) -> None:
        raise RuntimeError(f"part {a}-{b}")

    with pytest.raises(RuntimeError, match="part"):
        split_range(fail, 4, 2)
