"""Output files of the log tools (``dcukf export --csv/--npz``, ``dcukf plot --out``): ``-`` for standard output,
missing folders, targets that cannot be files.

Policy (the same for every dcukf option that names an output file): the name ``-`` means standard output
where the tool supports it; missing parent folders are created (as ``dcukf run --out`` and
``dcukf reproduce --out`` create theirs); a target that is an existing directory, or whose parent cannot be a
folder (a path component is a file), or that cannot be written is a :class:`LogError` naming the file and why.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import LogError

STDOUT = "-"


def is_stdout(target: str | os.PathLike[str]) -> bool:
    """True when ``target`` is ``-`` (standard output). ``./-`` names a file called ``-``."""
    return os.fspath(target) == STDOUT


def check_target(target: str | os.PathLike[str], what: str) -> Path:
    """Validate a file target without touching the disk: it must not be an existing directory, and its nearest
    existing ancestor must be a directory (so the missing folders can be created). ``what`` names the file in
    errors (e.g. ``"CSV file"``). Returns the target as a Path."""
    path = Path(target)
    if path.is_dir():
        raise LogError(
            f"cannot write the {what} {path}: it is an existing directory; give a file name inside it, "
            f"e.g. {path / ('out' + _example_suffix(what))}"
        )
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        tail = "" if ancestor == path.parent else f", so the folder {path.parent} cannot be created"
        raise LogError(f"cannot write the {what} {path}: {ancestor} is a file, not a folder{tail}")
    return path


def prepare_target(target: str | os.PathLike[str], what: str) -> Path:
    """``check_target``, then create the missing parent folders. Returns the target as a Path."""
    path = check_target(target, what)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(
            f"cannot write the {what} {path}: cannot create the folder {path.parent}: {exc.strerror or exc}"
        ) from None
    return path


def write_error(path: Path, what: str, exc: OSError) -> LogError:
    """The LogError for an OSError raised while writing ``path``."""
    return LogError(f"cannot write the {what} {path}: {exc.strerror or exc}")


def _example_suffix(what: str) -> str:
    return {"CSV file": ".csv", "NPZ file": ".npz"}.get(what, ".png")
