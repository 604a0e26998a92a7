"""``dcukf check SCENARIO``: print the detectability figures of a scenario (``dcukf.studies.detectability``)."""

from __future__ import annotations

from dcukf.studies.detectability import check_scenario


def check_command(source: str, window: int = 8, as_json: bool = False) -> int:
    """CLI: print the figures of ``check_scenario`` (``as_json``: as one JSON document)."""
    report = check_scenario(source, window)
    if as_json:
        from dcukf.commands.json_output import emit

        emit(report.to_dict())
    else:
        print(report.format())
    return 0
