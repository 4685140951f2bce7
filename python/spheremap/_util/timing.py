"""The one timing helper: wall time of repeated calls, and their median and spread."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["Times", "clock", "medians", "timed"]

T = TypeVar("T")


@dataclass(frozen=True)
class Times:
    """Wall times in seconds of repeated runs, with their median, min and max."""

    runs: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def min(self) -> float:
        return min(self.runs)

    @property
    def max(self) -> float:
        return max(self.runs)

    @property
    def spread(self) -> float:
        """(max - min) / median: 0 for identical runs."""
        m = self.median
        return (self.max - self.min) / m if m else 0.0


def clock(fn: Callable[[], T]) -> tuple[T, float]:
    """``fn()`` and its wall time in seconds (``time.perf_counter``)."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def timed(fn: Callable[[], T], repeats: int, *, warmup: int = 0) -> tuple[T, Times]:
    """The last result of ``repeats`` timed calls of ``fn`` (after ``warmup`` untimed ones)
    and their :class:`Times`. ``repeats`` below 1 counts as 1."""
    for _ in range(max(0, warmup)):
        fn()
    result, first = clock(fn)
    runs = [first]
    for _ in range(max(1, repeats) - 1):
        result, t = clock(fn)
        runs.append(t)
    return result, Times(tuple(runs))


def medians(runs: Sequence[Sequence[float]]) -> list[float]:
    """Column medians of ``runs[round][i]`` (interleaved rounds of several contenders)."""
    return [statistics.median(col) for col in zip(*runs, strict=True)]
