"""How to add an optional extra (``dask``, ``helics``, ``live``) to *this* dcukf, worded for how it was installed:
from a checkout (editable: ``pip install -e '<checkout>[extra]'``), from a wheel or a folder (``pip install
'<that file or folder>[extra]'``, as PEP 610's ``direct_url.json`` records it), or from an index
(``pip install 'dcukf[extra]'``); always with the interpreter that runs dcukf, and with the packages the extra
stands for, which can be installed on their own."""

from __future__ import annotations

import importlib.metadata as md
import json
import re
import sys
from urllib.parse import unquote, urlparse


def extra_packages(extra: str) -> list[str]:
    """The requirements dcukf's metadata lists under ``extra`` (e.g. ``['dask>=2024.1']``)."""
    try:
        requires = md.distribution("dcukf").requires or []
    except md.PackageNotFoundError:
        return []
    marker = re.compile(r"""extra\s*==\s*["']""" + re.escape(extra) + r"""["']""")
    return [r.split(";")[0].strip() for r in requires if marker.search(r)]


def installed_from() -> tuple[str, str | None]:
    """(how, where) dcukf was installed: ('checkout', folder), ('file', wheel or folder path) or ('index', None)."""
    from dcukf.plants.build import checkout_root

    root = checkout_root()
    if root is not None:
        return "checkout", str(root)
    try:
        text = md.distribution("dcukf").read_text("direct_url.json")
    except md.PackageNotFoundError:
        text = None
    if text:
        url = json.loads(text).get("url", "")
        if url.startswith("file://"):
            return "file", unquote(urlparse(url).path)
    return "index", None


def install_hint(extra: str, how: tuple[str, str | None] | None = None) -> str:
    """The command that adds ``extra`` to this dcukf (``how``: ``installed_from()`` unless given), and the
    packages of the extra."""
    kind, where = installed_from() if how is None else how
    pip = f"{sys.executable} -m pip install"
    if kind == "checkout":
        cmd = f"{pip} -e '{where}[{extra}]'"
    elif kind == "file":
        cmd = f"{pip} '{where}[{extra}]'"
    else:
        cmd = f"{pip} 'dcukf[{extra}]'"
    packages = extra_packages(extra)
    return cmd + (
        f" (or the packages themselves: pip install {' '.join(repr(p) for p in packages)})" if packages else ""
    )
