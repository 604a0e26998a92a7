"""``dcukf check SCENARIO``: print the detectability figures of a scenario (``dcukf.studies.detectability``)."""

from __future__ import annotations

from dcukf.studies.detectability import check_scenario


def check_command(source: str, window: int = 8) -> int:
    """CLI: print the figures of ``check_scenario``."""
    print(check_scenario(source, window).format())
    return 0
