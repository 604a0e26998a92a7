"""The exact base grid: rational sampling periods, the base period Δ, tick schedules and integer log time.

Every time on the grid is an integer tick count n times the exact base period Δ (a ``Fraction``); floats
are only produced for display or for an FMU call, from the exact value, never accumulated. A scenario value
becomes a rational by its decimal text: ``0.1`` -> 1/10 (``Fraction(str(0.1))``, not the binary float),
``"3/20"`` -> 3/20, ``2`` -> 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from dcukf.cosim.errors import ScenarioError

MAX_TICKS_PER_PERIOD = 10_000
NS_PER_S = 1_000_000_000


def to_fraction(value: object, key: str = "value") -> Fraction:
    """An exact rational from a scenario value: int, float (by its decimal repr) or a string such as
    ``"3/20"`` or ``"0.15"``. Booleans, non-finite floats and other types raise ``ScenarioError`` at ``key``."""
    if isinstance(value, bool):
        raise ScenarioError(f'expected a number (int, float or a string like "3/20"), got {value!r}', key=key)
    if isinstance(value, Fraction):
        return value
    if isinstance(value, int):
        return Fraction(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ScenarioError(f"expected a finite number, got {value!r}", key=key)
        return Fraction(repr(value))
    if isinstance(value, str):
        try:
            return Fraction(value.strip())
        except (ValueError, ZeroDivisionError):
            raise ScenarioError(
                f'cannot read {value!r} as an exact rational; write e.g. 0.05, "3/20" or 2', key=key
            ) from None
    raise ScenarioError(
        f'expected a number (int, float or a string like "3/20"), got {type(value).__name__} {value!r}', key=key
    )


def positive_fraction(value: object, key: str = "value") -> Fraction:
    """``to_fraction`` that also requires the value to be > 0."""
    q = to_fraction(value, key)
    if q <= 0:
        raise ScenarioError(f"must be > 0, got {value!r}", key=key)
    return q


def fraction_gcd(values: list[Fraction]) -> Fraction:
    """The greatest common divisor of positive rationals: the largest Δ with every value / Δ an integer."""
    if not values:
        raise ValueError("fraction_gcd of no values")
    den = math.lcm(*(v.denominator for v in values))
    return Fraction(math.gcd(*(v.numerator * (den // v.denominator) for v in values)), den)


def base_period(
    periods: Mapping[str, Fraction],
    given: Fraction | None = None,
    *,
    given_key: str = "base_period",
    max_ticks: int = MAX_TICKS_PER_PERIOD,
) -> Fraction:
    """The base period Δ [s] for the sampling ``periods`` (key path -> period [s]).

    Δ is the exact gcd of the periods, or ``given``, which must divide every period. A period of more than
    ``max_ticks`` base ticks is rejected (the periods are not commensurate within a sane bound); the error
    names the offending periods.
    """
    if given is None and not periods:
        raise ScenarioError("no sampling period to derive the base period from; give base_period", key=given_key)
    if given is not None:
        if given <= 0:
            raise ScenarioError(f"must be > 0, got {given}", key=given_key)
        bad = {k: p for k, p in periods.items() if (p / given).denominator != 1}
        if bad:
            listed = ", ".join(f"{k} = {_show(p)} s (= {_show(p / given)} base periods)" for k, p in bad.items())
            raise ScenarioError(
                f"base period {_show(given)} s does not divide every sampling period: {listed}; "
                f"a valid base period is any divisor of {_show(fraction_gcd(list(periods.values())))} s",
                key=given_key,
            )
        delta = given
    else:
        delta = fraction_gcd(list(periods.values()))
    too_long = {k: p for k, p in periods.items() if p / delta > max_ticks}
    if too_long:
        listed = ", ".join(f"{k} = {_show(p)} s ({p / delta} ticks)" for k, p in periods.items())
        raise ScenarioError(
            f"sampling periods {', '.join(too_long)} are not commensurate with the others within "
            f"{max_ticks} base ticks per period: base period {_show(delta)} s gives {listed}; "
            f"valid periods share a common divisor of at least 1/{max_ticks} of each",
            key=next(iter(too_long)),
        )
    return delta


def _show(q: Fraction) -> str:
    """A rational for messages: '0.05' when it has a short decimal form, else '3/7'."""
    f = float(q)
    return repr(f) if Fraction(repr(f)) == q else f"{q.numerator}/{q.denominator}"


def ticks_of(period: Fraction, delta: Fraction, key: str = "period") -> int:
    """How many base ticks ``period`` spans; it must be a whole number >= 1."""
    k = period / delta
    if k.denominator != 1 or k < 1:
        raise ScenarioError(
            f"{_show(period)} s is not a whole number of base periods {_show(delta)} s (= {_show(k)})", key=key
        )
    return int(k)


@dataclass(frozen=True)
class Schedule:
    """Sampling instants of one sensor: every ``every`` ticks starting at tick ``offset``.

    The sensor samples at tick n iff n >= offset and (n - offset) mod every == 0.
    """

    every: int
    offset: int = 0

    def __post_init__(self) -> None:
        if self.every < 1 or self.offset < 0:
            raise ValueError(f"Schedule needs every >= 1 and offset >= 0, got every={self.every}, offset={self.offset}")

    def samples_at(self, n: int) -> bool:
        """Whether the sensor samples at tick ``n``."""
        return n >= self.offset and (n - self.offset) % self.every == 0

    def mask(self, ticks: int) -> np.ndarray:
        """(ticks,) bool: sampling flag of ticks 0..ticks-1."""
        n = np.arange(ticks)
        return (n >= self.offset) & ((n - self.offset) % self.every == 0)

    def ticks(self, ticks: int) -> np.ndarray:
        """The sampling ticks among 0..ticks-1, ascending (int64)."""
        return np.arange(self.offset, ticks, self.every, dtype=np.int64)


@dataclass(frozen=True)
class Grid:
    """The base grid: exact period ``delta`` [s] and ``steps`` base periods.

    A run covers ticks n = 0, 1, ..., steps (``ticks = steps + 1`` instants, from t = 0 to t = steps Δ =
    duration): tick 0 is the initial instant, the plant makes ``steps`` doSteps.
    """

    delta: Fraction
    steps: int

    def __post_init__(self) -> None:
        if self.delta <= 0:
            raise ValueError(f"Grid.delta must be > 0, got {self.delta}")
        if self.steps < 0:
            raise ValueError(f"Grid.steps must be >= 0, got {self.steps}")
        if (self.delta * NS_PER_S).denominator != 1:
            raise ScenarioError(
                f"base period {_show(self.delta)} s is not a whole number of nanoseconds; log "
                f"time is integer ns, so choose periods that are multiples of 1 ns",
                key="base_period",
            )

    @classmethod
    def for_duration(cls, delta: Fraction, duration: Fraction, key: str = "duration") -> "Grid":
        """The grid covering [0, duration]; ``duration`` must be a whole number of base periods."""
        steps = duration / delta
        if steps.denominator != 1 or steps < 0:
            raise ScenarioError(
                f"{_show(duration)} s is not a whole number of base periods {_show(delta)} s "
                f"(= {_show(steps)}); valid durations are multiples of {_show(delta)} s",
                key=key,
            )
        return cls(delta, int(steps))

    @property
    def ticks(self) -> int:
        """Number of tick instants, steps + 1."""
        return self.steps + 1

    @property
    def duration(self) -> Fraction:
        return self.delta * self.steps

    @property
    def delta_ns(self) -> int:
        """Δ in integer nanoseconds (exact)."""
        return int(self.delta * NS_PER_S)

    def time(self, n: int) -> Fraction:
        """Exact time of tick n [s]."""
        return self.delta * n

    def t_ns(self, n: int) -> int:
        """Log time of tick n in integer nanoseconds, n Δ 1e9 exactly."""
        return int(n) * self.delta_ns

    def t(self, n: int) -> float:
        """Time of tick n [s] as float (display and FMU calls only), rounded once from the exact value."""
        return float(self.delta * n)

    def tick_at_or_after(self, time: Fraction) -> int:
        """The first tick n with n Δ >= time (exact)."""
        return max(0, math.ceil(time / self.delta))
