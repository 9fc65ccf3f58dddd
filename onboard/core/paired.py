"""Paired, interleaved measurements: what lets a benchmark resolve its goal on a noisy,
shared machine.

A benchmark that runs condition A for a minute and then B for a minute measures the
machine's drift as much as the difference (this 2-core VM's speed moves several-fold
between days and ±10 % within minutes). Here the two conditions alternate in many short
windows, in the order A B B A A B B A … (each pair's order alternates, so that a steady
drift cancels over two pairs; A B A B … where B works on what its pair's A did), each
pair gives one ratio, and the figure is the median
ratio with a 95 % interval by bootstrap over the pairs. The goal's verdict follows from
the interval: **met** when all of it is on the goal's side, **not met** when all of it
is on the other, **not resolved** when it straddles the goal — then more pairs, not a
luckier run.

CPU time per frame (the process's CPU seconds over the frames) is reported beside the
wall-clock rate: a busy neighbour slows the wall clock far more than it changes the CPU
a frame takes.

Pure: the values are arguments. Used by the benchmarks (``tools/bench_*.py``) and by
``onboard bench``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Iterator, List, Sequence, Tuple

import numpy as np

#: The interval's confidence, and how many bootstrap resamples make it.
CONFIDENCE = 0.95
RESAMPLES = 4000

#: The verdicts.
MET, NOT_MET, NOT_RESOLVED = "met", "not met", "not resolved"
#: Fewer pairs than this resolve no goal, whatever their interval: two or three pairs'
#: bootstrap interval is little more than their range.
MIN_PAIRS = 5


@dataclass(frozen=True)
class Estimate:
    """The median of per-pair values and its bootstrap interval."""

    median: float
    low: float
    high: float
    pairs: int


def median(values: Sequence[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    if n == 0:
        raise ValueError("the median of no values")
    middle = n // 2
    return ordered[middle] if n % 2 else (ordered[middle - 1] + ordered[middle]) / 2


def estimate(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> Estimate:
    """The median of ``values`` (one per pair) and its percentile-bootstrap interval at
    ``confidence``: the pairs resampled with replacement ``resamples`` times (seeded: the
    same values give the same interval). One pair gives an interval of that one value —
    no interval at all."""
    if not values:
        raise ValueError("no pairs to estimate from")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be within (0, 1), got {confidence}")
    centre = median(values)
    if len(values) == 1:
        return Estimate(centre, centre, centre, 1)
    n = len(values)
    draws = np.random.default_rng(seed).integers(0, n, (resamples, n))
    medians = np.sort(np.median(np.asarray(values, dtype=np.float64)[draws], axis=1))
    tail = (1 - confidence) / 2
    low = float(medians[int(tail * (resamples - 1))])
    high = float(medians[round((1 - tail) * (resamples - 1))])
    return Estimate(centre, low, high, n)


def verdict(value: Estimate, goal: float, at_least: bool) -> str:
    """Whether ``value`` meets a goal of "at least ``goal``" (``at_least``) or "at most
    ``goal``": by its whole interval; fewer than MIN_PAIRS pairs never resolve a goal."""
    if value.pairs < MIN_PAIRS:
        return NOT_RESOLVED
    if at_least:
        if value.low >= goal:
            return MET
        return NOT_MET if value.high < goal else NOT_RESOLVED
    if value.high <= goal:
        return MET
    return NOT_MET if value.low > goal else NOT_RESOLVED


def describe(
    name: str,
    value: Estimate,
    goal: float,
    at_least: bool,
    scale: float = 100.0,
    unit: str = " %",
    digits: int = 1,
) -> str:
    """One line: the median, its interval, the pairs, the goal and the verdict."""

    def shown(x: float) -> str:
        return f"{x * scale:.{digits}f}{unit}"

    sign = ">=" if at_least else "<="
    return (
        f"{name}: median {shown(value.median)}, 95 % interval {shown(value.low)} to "
        f"{shown(value.high)} over {value.pairs} pairs   goal {sign} {shown(goal)}: "
        f"{verdict(value, goal, at_least)}"
    )


def schedule(pairs: int, alternate: bool = True) -> Iterator[Tuple[int, str]]:
    """(pair, condition) in the order A B B A A B B A … (``alternate``), else A B A B … —
    for a B that works on what its pair's A did (the same frames again): ``pairs``
    pairs."""
    for pair in range(pairs):
        order = ("b", "a") if alternate and pair % 2 else ("a", "b")
        for condition in order:
            yield pair, condition


def ratios(
    windows: Sequence[Tuple[int, str, float]], of: Callable[[float, float], float]
) -> List[float]:
    """One value per pair from windows (pair, condition, figure): ``of(a, b)`` for each
    pair that has both."""
    by_pair: Dict[int, Dict[str, float]] = {}
    for pair, condition, figure in windows:
        by_pair.setdefault(pair, {})[condition] = figure
    return [of(p["a"], p["b"]) for _, p in sorted(by_pair.items()) if "a" in p and "b" in p]
