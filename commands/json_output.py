"""``--json``: the report of a command as strict JSON on standard output (``json.dumps`` with
``allow_nan=False`` of ``cosim.campaign.summary.strict_json``: a value that does not exist, NaN or ±inf, is
null), one document per command; README's "Machine-readable output" shows one per command."""

from __future__ import annotations

import json
import sys
from typing import Any

from dcukf.cosim.campaign.summary import strict_json


def dumps(doc: Any) -> str:
    """``doc`` as strict, indented JSON (non-finite floats as null, numpy made plain)."""
    return json.dumps(strict_json(doc), indent=2, allow_nan=False, ensure_ascii=False)


def emit(doc: Any) -> None:
    """Print ``doc`` as strict JSON to standard output."""
    sys.stdout.write(dumps(doc) + "\n")
    sys.stdout.flush()
