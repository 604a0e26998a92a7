"""numba, imported once with its cache in the per-user cache folder, and the compile announcement.

``NUMBA_CACHE_DIR`` is set before numba is imported (unless the user set it): ``platformdirs.user_cache_dir
("dcukf")/numba``, so an install in a read-only location still caches its compiled kernels (numba's
default is a ``__pycache__`` beside the source). :func:`available` says whether numba can be imported
(it is a dependency, but a platform without a wheel still runs the numpy groups), :func:`unavailable_reason`
why not. :func:`warm` compiles (or loads from the cache) a set of kernels by calling them once on small
inputs, and prints one line on stderr with the duration when something had to be compiled.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

_numba = None
_error: str | None = None


def cache_dir() -> Path:
    """Where numba caches the compiled kernels: ``$NUMBA_CACHE_DIR`` when set, else the per-user cache folder
    of platformdirs (``.../dcukf/numba``)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given)
    import platformdirs

    return Path(platformdirs.user_cache_dir("dcukf", appauthor=False)) / "numba"


def _load():
    global _numba, _error
    if _numba is not None or _error is not None:
        return _numba
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))
    try:
        import numba
    except Exception as exc:  # no wheel for this platform / Python, or a broken install
        _error = f"numba cannot be imported ({type(exc).__name__}: {exc})"
        return None
    _numba = numba
    return numba


def available() -> bool:
    """Whether the compiled kernels can run here (numba imports)."""
    return _load() is not None


def unavailable_reason() -> str | None:
    """Why the compiled kernels cannot run (None when they can)."""
    _load()
    return _error


def njit(fn: Callable | None = None, *, inline: bool = False) -> Callable:
    """``numba.njit(cache=True)`` with numpy's error model (a float division by zero gives inf instead of a
    Python exception: no check per division; the kernels test their pivots themselves), no fastmath (it
    measured slower here and changes rounding); the plain Python function when numba is missing (never called
    then: the groups fall back to numpy). ``inline``: inlined into its callers at numba's IR level (the small
    helpers: a dimension their caller knows at compile time becomes a constant in them, see
    :mod:`blocks.kernels.small`)."""
    if fn is None:
        return lambda f: njit(f, inline=inline)
    numba = _load()
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always" if inline else "never")(fn)


_warmed: set[str] = set()


def warm(name: str, calls: Sequence[Callable[[], object]], dispatchers: Sequence[object], stream=None) -> float:
    """Run ``calls`` once (each calls some of the kernels ``dispatchers`` on small inputs, so numba compiles
    them or loads them from its cache); once per process and ``name``. When anything was compiled (new cache
    misses of the dispatchers), print one line on ``stream`` (stderr) with the duration. Returns the seconds
    taken (0 when already warm)."""
    if name in _warmed:
        return 0.0

    def misses() -> int:
        return sum(sum(d.stats.cache_misses.values()) for d in dispatchers if hasattr(d, "stats"))

    before = misses()
    t0 = time.perf_counter()
    for call in calls:
        call()
    dt = time.perf_counter() - t0
    _warmed.add(name)
    if misses() > before:
        print(
            f"dcukf: compiled the {name} kernels in {dt:.1f} s (cached in {cache_dir()})",
            file=stream or sys.stderr,
            flush=True,
        )
    return dt
