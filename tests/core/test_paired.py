"""The paired benchmarks' statistics: the interval holds what it should, the verdict
follows the interval, and the schedule alternates each pair's order."""

from __future__ import annotations

import random

import pytest

from onboard.core import paired


def test_the_median_and_its_interval_hold_the_centre_of_noisy_pairs() -> None:
    draw = random.Random(1)
    values = [0.9 + draw.gauss(0, 0.05) for _ in range(40)]
    value = paired.estimate(values)
    assert value.pairs == 40
    assert value.low < value.median < value.high
    assert value.low < 0.9 < value.high
    assert value.high - value.low < 0.1  # 40 pairs narrow it well below the spread
    assert paired.estimate(values) == value  # seeded: reproducible
    wider = paired.estimate(values[:8])
    assert wider.high - wider.low > value.high - value.low


def test_the_verdict_is_the_intervals_side_of_the_goal() -> None:
    above = paired.Estimate(0.97, 0.96, 0.99, 10)
    below = paired.Estimate(0.90, 0.88, 0.93, 10)
    straddling = paired.Estimate(0.95, 0.93, 0.97, 10)
    assert paired.verdict(above, 0.95, at_least=True) == paired.MET
    assert paired.verdict(below, 0.95, at_least=True) == paired.NOT_MET
    assert paired.verdict(straddling, 0.95, at_least=True) == paired.NOT_RESOLVED
    assert paired.verdict(below, 0.95, at_least=False) == paired.MET
    assert paired.verdict(above, 0.95, at_least=False) == paired.NOT_MET
    assert paired.verdict(straddling, 0.95, at_least=False) == paired.NOT_RESOLVED
    # Too few pairs never resolve a goal, however far from it.
    assert paired.verdict(paired.estimate([2.0]), 0.95, at_least=True) == paired.NOT_RESOLVED
    few = paired.estimate([2.0, 2.1, 2.2, 2.3])
    assert paired.verdict(few, 0.95, at_least=True) == paired.NOT_RESOLVED
    assert paired.verdict(paired.estimate([2.0, 2.1, 2.2, 2.3, 2.4]), 0.95, True) == paired.MET
    line = paired.describe("service / bare", below, 0.95, at_least=True)
    assert line == (
        "service / bare: median 90.0 %, 95 % interval 88.0 % to 93.0 % over 10 pairs   "
        "goal >= 95.0 %: not met"
    )


def test_the_schedule_alternates_each_pairs_order_and_ratios_pair_them() -> None:
    order = list(paired.schedule(3))
    assert order == [(0, "a"), (0, "b"), (1, "b"), (1, "a"), (2, "a"), (2, "b")]
    assert list(paired.schedule(2, alternate=False)) == [(0, "a"), (0, "b"), (1, "a"), (1, "b")]
    windows = [(0, "a", 9.0), (0, "b", 10.0), (1, "b", 8.0), (1, "a", 6.0), (2, "a", 1.0)]
    assert paired.ratios(windows, lambda a, b: a / b) == [0.9, 0.75]  # pair 2 incomplete


def test_nothing_to_estimate_is_an_error_not_a_figure() -> None:
    with pytest.raises(ValueError, match="no pairs"):
        paired.estimate([])
    with pytest.raises(ValueError, match="confidence"):
        paired.estimate([1.0, 2.0], confidence=1.0)
