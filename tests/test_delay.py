"""Delay models: the newest-sample-arrived rule on hand-built timelines."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_control import ConstantDelay, ParameterError, UniformDelay, ages_from_arrivals


def test_newest_arrived_sample_wins_over_late_arrivals():
    # samples at 0,1,2,3 ms; sample 1 is slow (arrives at 3.5 ms), sample 2 fast
    s = np.array([0.0, 1.0, 2.0, 3.0]) * 1e-3
    d = np.array([0.2, 2.5, 0.3, np.nan]) * 1e-3  # sample 3 is lost
    ticks = np.array([0.0, 0.5, 1.5, 2.5, 3.6, 5.0]) * 1e-3
    ages = ages_from_arrivals(s, d, ticks)
    # 0 ms: nothing arrived -> initial state (age = t); 0.5: sample 0; 1.5: still sample 0;
    # 2.5: sample 2 (sample 1 not there yet); 3.6: sample 1 arrived but is older -> sample 2
    expected = np.array([0.0, 0.5, 1.5, 0.5, 1.6, 3.0]) * 1e-3
    np.testing.assert_allclose(ages, expected, atol=1e-15)


def test_uniform_delay_ages_are_bounded_and_seeded():
    ticks = np.arange(20000) * 1e-4
    m = UniformDelay(2e-4, 1.2e-3)
    a1 = m.ages(ticks, np.random.default_rng(1))
    a2 = m.ages(ticks, np.random.default_rng(1))
    np.testing.assert_array_equal(a1, a2)
    steady = a1[20:]
    assert steady.min() >= 2e-4 - 1e-15
    assert steady.max() <= 1.2e-3 + 1e-4 + 1e-12  # a stale sample is at most a period older
    assert ConstantDelay(1e-3).ages(ticks[:3], None).tolist() == [1e-3] * 3


def test_bad_delay_settings():
    with pytest.raises(ParameterError, match="max_s"):
        UniformDelay(2e-3, 1e-3)
    with pytest.raises(ParameterError, match="delays must be >= 0"):
        ages_from_arrivals(np.array([0.0]), np.array([-1.0]), np.array([0.0]))


def _ages_by_definition(s, d, ticks):
    """The rule written out: at each tick, the newest sample among those arrived."""
    out = []
    for tj in ticks:
        got = [si for si, di in zip(s, d, strict=True)
               if np.isfinite(di) and si + di <= tj + 1e-12]
        out.append(max(tj - (max(got) if got else 0.0), 0.0))
    return np.array(out)


@pytest.mark.parametrize("ordered", [True, False])
def test_ages_follow_the_rule_on_random_timelines(ordered):
    # on a coarse lattice, so that arrivals fall exactly on ticks and overtake each other;
    # ordered ticks take the fast path, shuffled ones the general one
    rng = np.random.default_rng(14)
    for _ in range(300):
        k, j = rng.integers(0, 25), rng.integers(0, 30)
        s = np.sort(rng.integers(0, 20, k) * 0.5e-3)
        d = rng.integers(0, 8, k) * 0.25e-3
        d[rng.random(k) < 0.2] = np.nan
        ticks = np.sort(rng.integers(0, 50, j) * 0.25e-3)
        if not ordered:
            rng.shuffle(ticks)
        np.testing.assert_array_equal(ages_from_arrivals(s, d, ticks),
                                      _ages_by_definition(s, d, ticks))
