"""The exact base grid: rationals from scenario values, Δ = gcd, schedules, integer-ns log time."""

from fractions import Fraction

import numpy as np
import pytest

from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.core.grid import Grid, Schedule, base_period, fraction_gcd, positive_fraction, ticks_of, to_fraction


@pytest.mark.parametrize(
    "value, expected",
    [
        (0.1, Fraction(1, 10)),
        ("3/20", Fraction(3, 20)),
        (2, Fraction(2)),
        ("0.15", Fraction(3, 20)),
        (0.05, Fraction(1, 20)),
        (1e-3, Fraction(1, 1000)),
        (" 1/3 ", Fraction(1, 3)),
    ],
)
def test_to_fraction_uses_the_decimal_text(value, expected):
    assert to_fraction(value) == expected


def test_to_fraction_is_not_the_binary_float():
    assert to_fraction(0.1) != Fraction(0.1)  # Fraction(0.1) is 3602879701896397/36028797018963968


@pytest.mark.parametrize("bad", [True, float("nan"), float("inf"), "abc", "1/0", None, [0.1]])
def test_to_fraction_rejects(bad):
    with pytest.raises(ScenarioError, match="period"):
        to_fraction(bad, key="sensors[0].period")


def test_positive_fraction_rejects_zero_and_negative():
    for v in (0, -0.1, "-3/20"):
        with pytest.raises(ScenarioError, match="must be > 0"):
            positive_fraction(v, "duration")


def test_gcd_of_rationals():
    assert fraction_gcd([Fraction(1, 10), Fraction(3, 20)]) == Fraction(1, 20)
    assert fraction_gcd([Fraction(1, 5), Fraction(3, 10)]) == Fraction(1, 10)
    assert fraction_gcd([Fraction(2, 3), Fraction(1, 2)]) == Fraction(1, 6)
    assert fraction_gcd([Fraction(7, 20)]) == Fraction(7, 20)


def test_base_period_from_scenario_values():
    P = {"a": to_fraction(0.1), "b": to_fraction("3/20")}
    assert base_period(P) == Fraction(1, 20)
    # floats that are not exact in binary still give the exact gcd: 0.2 and 0.3 -> 0.1
    assert base_period({"a": to_fraction(0.2), "b": to_fraction(0.3)}) == Fraction(1, 10)
    assert base_period({"a": to_fraction(0.1), "b": to_fraction(0.3)}) == Fraction(1, 10)


def test_given_base_period_must_divide_every_period():
    P = {"sensors[0].period": to_fraction(0.2), "sensors[1].period": to_fraction(0.3)}
    assert base_period(P, Fraction(1, 20)) == Fraction(1, 20)
    with pytest.raises(ScenarioError) as e:
        base_period(P, Fraction(3, 40))
    msg = str(e.value)
    assert msg.startswith("base_period:") and "sensors[0].period" in msg and "0.1" in msg


def test_incommensurate_periods_rejected_naming_them():
    P = {"sensors[0].period": to_fraction(0.1), "sensors[1].period": to_fraction(0.10001)}
    with pytest.raises(ScenarioError) as e:
        base_period(P)
    msg = str(e.value)
    assert e.value.key == "sensors[1].period"
    assert "sensors[1].period" in msg and "0.10001" in msg and "10001 ticks" in msg
    # exactly 10,000 ticks per period is still accepted
    assert base_period({"a": Fraction(1), "b": Fraction(1, 10_000)}) == Fraction(1, 10_000)
    with pytest.raises(ScenarioError, match="a = 1"):
        base_period({"a": Fraction(1), "b": Fraction(1, 10_001)})


def test_ticks_of():
    assert ticks_of(Fraction(3, 10), Fraction(1, 10)) == 3
    with pytest.raises(ScenarioError, match="not a whole number"):
        ticks_of(Fraction(1, 4), Fraction(1, 10), "sensors[0].period")


def test_grid_duration_and_ticks():
    g = Grid.for_duration(to_fraction(0.1), to_fraction(10.0))
    assert (g.steps, g.ticks, g.duration) == (100, 101, Fraction(10))
    with pytest.raises(ScenarioError, match="duration: 10.05 s is not a whole number of base periods"):
        Grid.for_duration(to_fraction(0.1), to_fraction(10.05))


def test_log_time_is_exact_integer_ns():
    g = Grid.for_duration(to_fraction(0.1), Fraction(10**6))
    assert 3 * 0.1 * 1e9 != 300_000_000  # the float way is off
    assert g.t_ns(3) == 300_000_000 and isinstance(g.t_ns(3), int)
    n = 9_999_999
    assert g.t_ns(n) == n * 100_000_000
    assert all(g.t_ns(k) == int(g.time(k) * 10**9) for k in range(0, 2000, 7))
    assert g.t(3) == 0.3
    g3 = Grid.for_duration(Fraction(3, 20), Fraction(60))
    assert g3.t_ns(7) == 1_050_000_000


def test_base_period_must_be_whole_nanoseconds():
    with pytest.raises(ScenarioError, match="nanoseconds"):
        Grid(Fraction(1, 3), 3)


def test_three_two_schedule_samples_exactly_at_multiples():
    T = 601
    n = np.arange(T)
    two, three = Schedule(2), Schedule(3)
    assert np.array_equal(two.mask(T), n % 2 == 0)
    assert np.array_equal(three.mask(T), n % 3 == 0)
    assert np.array_equal(two.ticks(T), n[n % 2 == 0])
    assert [k for k in range(T) if three.samples_at(k)] == list(n[n % 3 == 0])
    # some tick gets a sample from either group exactly when n mod 2 == 0 or n mod 3 == 0
    assert np.array_equal(two.mask(T) | three.mask(T), (n % 2 == 0) | (n % 3 == 0))


def test_schedule_with_offset():
    s = Schedule(every=3, offset=2)
    expected = [k for k in range(40) if k >= 2 and (k - 2) % 3 == 0]
    assert list(s.ticks(40)) == expected == [k for k in range(40) if s.samples_at(k)]
    assert list(np.flatnonzero(s.mask(40))) == expected
    assert not s.samples_at(0) and not s.samples_at(1) and s.samples_at(2)
    big = Schedule(every=2, offset=7)  # an offset beyond one period just starts later
    assert list(big.ticks(14)) == [7, 9, 11, 13]
    with pytest.raises(ValueError):
        Schedule(0)
