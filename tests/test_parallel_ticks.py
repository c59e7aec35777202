"""Workers' summed ticks and the frozen garbage collector (``experiments/parallel.py``)."""

from __future__ import annotations

import gc

import pytest

from swf_gtsam.experiments import parallel
from swf_gtsam.experiments.parallel import map_unordered, tick


def test_tick_sender_sums_ticks_and_sends_them_on_flush() -> None:
    sent: list[int] = []
    sender = parallel._TickSender(sent.append, interval=3600.0)
    for n in (1, 2, 3):
        sender(n)
    assert sent == []  # within the interval: summed, not sent
    sender.flush()
    assert sent == [6]
    sender.flush()
    assert sent == [6]  # nothing pending: nothing sent
    every = parallel._TickSender(sent.append, interval=0.0)
    every(4)
    every(5)
    assert sent == [6, 4, 5]  # interval 0: each tick sent at once


def _ticking_then_count(n: int) -> tuple[int, int]:
    for _ in range(n):
        tick(1)
    return n, gc.get_freeze_count()


@pytest.mark.parametrize("jobs", [1, 2])
def test_every_tick_of_a_task_arrives_before_its_result(jobs: int) -> None:
    seen: list[int] = []
    done = 0
    for n, frozen in map_unordered(_ticking_then_count, [3, 5, 7, 11], jobs, progress=seen.append):
        done += n
        assert sum(seen) >= done  # the task's ticks came first
        assert frozen > 0  # the tasks ran with the objects alive before them frozen
    assert sum(seen) == 26
    assert gc.get_freeze_count() == 0  # jobs == 1: unfrozen afterwards


def test_a_failing_task_still_unfreezes() -> None:
    def failing(_: int) -> None:
        raise ValueError("task failed")

    with pytest.raises(ValueError, match="task failed"):
        list(map_unordered(failing, [0], 1))
    assert gc.get_freeze_count() == 0
