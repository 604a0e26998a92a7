"""Provenance both applications record: the git commit of the dcukf checkout they ran from."""

from __future__ import annotations

import subprocess
from pathlib import Path


def git_commit(root: Path | None) -> str:
    """Short commit of the dcukf checkout ``root`` (marked when it has uncommitted changes); ``unknown`` for an
    installed dcukf (no checkout: a git repository around site-packages is not ours) or without git."""
    if root is None:
        return "unknown"
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
        )
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if out.returncode == 0:
            return out.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"
