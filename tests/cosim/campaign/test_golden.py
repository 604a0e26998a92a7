"""dcukf's own golden traces: every built-in scenario reproduces its stored short log (tests/golden/<name>/)
within the documented tolerances, a deliberate change in a filter is caught with a readable message, and
``dcukf golden update`` rewrites a fixture only when it changed."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

import dcukf.blocks.weights
from dcukf.cosim.campaign import engines as campaign
from dcukf.cosim.campaign.golden import MANIFEST, GoldenError, Manifest
from dcukf.commands import golden
from dcukf.commands.cli import main
from dcukf.commands.golden import (
    ATOL,
    GOLDEN_DURATIONS,
    GOLDEN_EXCLUDED,
    RTOL,
    compare_golden,
    golden_dir,
    update_golden,
)
from dcukf.cosim.config.files import list_builtin


def test_every_builtin_has_a_golden_duration():
    assert sorted([*GOLDEN_DURATIONS, *GOLDEN_EXCLUDED]) == sorted(n for n, _ in list_builtin())
    assert not set(GOLDEN_DURATIONS) & set(GOLDEN_EXCLUDED)


@pytest.mark.parametrize("name", sorted(GOLDEN_DURATIONS))
def test_golden_trace_reproduces(name, tmp_path):
    folder = golden_dir() / name
    assert (folder / MANIFEST).is_file(), f"no golden trace for {name}: run 'dcukf golden update'"
    m = Manifest.load(folder / MANIFEST)
    assert (m.runs, m.duration, m.logs) == (1, GOLDEN_DURATIONS[name], ("run0000.mcap",))
    assert (m.rtol, m.atol) == (RTOL, ATOL)
    result = compare_golden(name, tmp_path)
    assert result.ok, result.format(verbose=True)
    assert len(result.reports[0].topics) >= 10  # truth, sensors, and every estimator's estimate/diagnostics/network
    assert (tmp_path / "logs" / "run0000.mcap").is_file()  # the new run was kept where asked


@pytest.mark.parametrize("name", ["three_inertia_multirate", "power_grid_14"])
def test_golden_traces_hold_with_the_noise_drawn_in_small_chunks(name, tmp_path, monkeypatch):
    """The noise is drawn from each run's streams a chunk of ticks at a time (``cosim.run.streams``); numpy's
    Generator gives the same numbers in chunks of 7 ticks as in one chunk, so the fixtures hold unchanged."""
    import dcukf.cosim.run.streams as streams

    monkeypatch.setattr(streams, "CHUNK", 7)
    result = compare_golden(name, tmp_path)
    assert result.ok, result.format(verbose=True)


def _openblas_in_numpy() -> bool:
    import numpy as np

    try:
        return "openblas" in str(np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]).lower()
    except Exception:
        return False


@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or not _openblas_in_numpy(),
    reason="selects OpenBLAS's x86-64 kernels",
)
def test_golden_traces_hold_with_another_cpus_blas_kernels(tmp_path):
    """The fixtures are checked on whatever CPU CI gets: with OpenBLAS's Nehalem kernels (no FMA, other
    rounding than this machine's) the three-inertia fixtures, the sensitive ones, still agree within their
    tolerances. They did not before the subspace filter propagated deviations (its diverging runs
    cancelled |x| ~ 1e10 against the points' spread, amplifying a kernel's last bits past 1e-6)."""
    env = {**os.environ, "OPENBLAS_CORETYPE": "Nehalem"}
    args = [
        "golden",
        "check",
        "three_inertia_single_rate",
        "three_inertia_multirate",
        "--dir",
        str(golden_dir()),
        "--out",
        str(tmp_path),
    ]
    p = subprocess.run(
        [sys.executable, "-c", f"from dcukf.commands.cli import main; raise SystemExit(main({args!r}))"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count(": OK: ") == 2, p.stdout


def _perturb_fusion_weights(monkeypatch) -> None:
    """Every receiver's combination weights moved by 1e-3 toward its own estimate (in the numpy groups, which
    the run then uses: the compiled kernels compute their weights inside numba)."""
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")
    original = dcukf.blocks.weights.renormalize

    def perturbed(c, delivered, own):
        w = original(c, delivered, own).copy()  # (k, B)
        w[own] += 1e-3
        return w / w.sum(axis=0, keepdims=True)

    patched = 0
    for mod in list(sys.modules.values()):
        if getattr(mod, "__name__", "").startswith("dcukf.blocks") and getattr(mod, "renormalize", None) is original:
            monkeypatch.setattr(mod, "renormalize", perturbed)
            patched += 1
    assert patched, "no module uses blocks.weights.renormalize"
    monkeypatch.setattr(campaign, "_setup_cache", {})


def test_changed_filter_fails_golden_with_readable_message(tmp_path, monkeypatch):
    """Perturb the combination weights every receiver uses by 1e-3: the golden test must fail and name the
    first differing topic, field, node and tick with both values."""
    _perturb_fusion_weights(monkeypatch)
    result = compare_golden("wac_single_rate", tmp_path)
    assert not result.ok
    text = result.format()
    run, first = result.first
    assert run == 0 and first.topic.startswith("/estimators/") and first.kind == "value"
    assert first.topic in text and first.field in text and f"tick {first.tick}" in text
    assert first.node is not None and f"node{first.node}" in text
    assert repr(first.a) in text and repr(first.b) in text
    assert "DIFFERENT" in text and f"{RTOL:g}" in text and f"{ATOL:g}" in text
    assert not result.notes  # same scenario, FMU, log format and version: nothing else to report


def _snapshot(folder):
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.iterdir())}


def test_update_rewrites_only_what_changed(tmp_path, monkeypatch, capsys):
    name = "wac_single_rate"
    assert update_golden([name], directory=tmp_path) == 0
    assert f"{name}: new:" in capsys.readouterr().out
    folder = tmp_path / name
    assert sorted(p.name for p in folder.iterdir()) == [MANIFEST, "run0000.mcap"]
    for p in folder.iterdir():  # an old mtime, so a rewrite cannot hide in the clock's grain
        os.utime(p, ns=(1_000_000_000, 1_000_000_000))
    before = _snapshot(folder)

    # nothing changed: the second update touches no file (same bytes, same mtime)
    assert main(["golden", "update", name, "--dir", str(tmp_path)]) == 0
    assert f"{name}: unchanged" in capsys.readouterr().out
    assert _snapshot(folder) == before

    # the filter moved beyond tolerance: the log is rewritten, and the output says where it moved
    _perturb_fusion_weights(monkeypatch)
    assert update_golden([name], directory=tmp_path) == 0
    out = capsys.readouterr().out
    assert f"{name}: changed:" in out and "run 0 moved beyond tolerance: /estimators/" in out
    after = _snapshot(folder)
    assert after["run0000.mcap"][0] != before["run0000.mcap"][0]
    assert after[MANIFEST][0] == before[MANIFEST][0]  # same settings and provenance: same manifest
    monkeypatch.undo()
    monkeypatch.setattr(campaign, "_setup_cache", {})

    # a changed setting is a reason by itself (here the golden duration)
    monkeypatch.setitem(golden.GOLDEN_DURATIONS, name, "2")
    assert update_golden([name], directory=tmp_path) == 0
    out = capsys.readouterr().out
    assert f"{name}: changed:" in out and "duration 3 recorded, 2 now" in out
    assert Manifest.load(folder / MANIFEST).duration == "2"


def test_update_takes_builtin_names_only(tmp_path, capsys):
    with pytest.raises(GoldenError, match=r"unknown built-in scenario 'wac_single'; did you mean 'wac_single_rate'"):
        update_golden(["wac_single"], directory=tmp_path)
    assert main(["golden", "update", "oscillator.toml", "--dir", str(tmp_path)]) == 2
    assert "'dcukf golden record' for other scenarios" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
