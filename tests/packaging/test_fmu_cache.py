"""Where built FMUs go: ``fmus/`` of a checkout, else the per-user cache folder, ``DCUKF_FMU_CACHE`` first;
how a checkout is recognized; built FMUs carry the user's umask."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dcukf.plants import build

ROOT = Path(__file__).resolve().parents[2]


def test_this_checkout_is_recognized():
    assert build.checkout_root() == ROOT


@pytest.mark.parametrize(
    "pyproject, expected",
    [
        ('[project]\nname = "dcukf"\n[tool.setuptools]\npackage-dir = { "dcukf" = "." }\n', True),
        ('[project]\nname = "other"\n[tool.setuptools]\npackage-dir = { "dcukf" = "." }\n', False),
        ('[project]\nname = "dcukf"\n[tool.setuptools]\npackage-dir = { "dcukf" = "src" }\n', False),
        ('[project]\nname = "dcukf"\n', False),
        ("[project\nname = ", False),
        (None, False),
    ],
)
def test_is_checkout(tmp_path, pyproject, expected):
    if pyproject is not None:
        (tmp_path / "pyproject.toml").write_text(pyproject)
    assert build.is_checkout(tmp_path) is expected


def test_default_cache_dir(tmp_path, monkeypatch):
    monkeypatch.delenv("DCUKF_FMU_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert build.default_cache_dir() == ROOT / "fmus"  # a checkout
    monkeypatch.setattr(build, "checkout_root", lambda: None)  # an installed dcukf
    assert build.default_cache_dir() == tmp_path / "xdg" / "dcukf" == build.user_cache_dir()
    monkeypatch.setenv("DCUKF_FMU_CACHE", str(tmp_path / "mine"))  # the override wins
    assert build.default_cache_dir() == tmp_path / "mine"


def _stale(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / "wac-fmi2-0123456789abcdef.fmu"
    p.write_bytes(b"an older build")
    return p


def test_built_fmu_has_the_umask_and_the_shared_user_cache_keeps_other_versions(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    user, own = build.user_cache_dir(), tmp_path / "own"
    stale_user, stale_own = _stale(user), _stale(own)
    old = os.umask(0o027)
    try:
        a = build.build_fmu("wac", 2, cache_dir=user, force=True)
        os.umask(0o022)
        b = build.build_fmu("wac", 2, cache_dir=own, force=True)
    finally:
        os.umask(old)
    assert a.stat().st_mode & 0o777 == 0o640 and b.stat().st_mode & 0o777 == 0o644
    assert a.read_bytes() == b.read_bytes()
    assert stale_user.exists()  # another dcukf version sharing the per-user cache may still use it
    assert not stale_own.exists()  # a cache of its own: older builds of the plant are removed
    assert not [p for p in (*user.iterdir(), *own.iterdir()) if p.name.startswith(".tmp-")]
