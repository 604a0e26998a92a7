"""What every command does when Ctrl-C, SIGTERM or SIGHUP stops it (``cosim.campaign.signals``): one line
naming the signal, the partial ``summary.json`` of a campaign that was running (its finished runs and logs are
kept in its folder), and the shell's exit code for that signal."""

from __future__ import annotations

import sys

from dcukf.cosim.campaign.signals import exit_code, stopped_by


def report_interrupted(exc: KeyboardInterrupt, hint: str = "") -> int:
    """Print the interruption, write the interrupted campaign's summary (a ``CampaignInterrupted`` with an
    output folder) and return the exit code (130, 143 or 129)."""
    from dcukf.cosim.campaign.engines import CampaignInterrupted

    where = ""
    if isinstance(exc, CampaignInterrupted) and exc.result.out is not None:
        from dcukf.commands.run import write_summary

        path = exc.result.out / "summary.json"
        try:
            write_summary(exc.result, path)
            where = f"; partial summary of campaign '{exc.result.scenario.name}' in {path}"
        except OSError as err:
            where = f"; the partial summary could not be written to {path} ({err.strerror or err})"
    print(f"dcukf: interrupted{stopped_by()}{where}" + (f"; {hint}" if hint else ""), file=sys.stderr)
    return exit_code()
