"""``dcukf estimators`` and the generated tables of docs/scenarios.md read the registries' declarations; the
doc holds exactly the rendered tables, so it cannot go stale."""

from __future__ import annotations

import re
from pathlib import Path

from dcukf.blocks.estimators import ESTIMATORS
from dcukf.commands.cli import main
from dcukf.commands.estimators import BEGIN, END, markdown_sections, markdown_text
from dcukf.cosim.core.links import LINK_MODELS

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"


def test_docs_hold_exactly_the_generated_tables():
    text = DOC.read_text()
    for name, body in markdown_sections().items():
        begin = BEGIN.format(name)
        assert text.count(begin) == 1, f"docs/scenarios.md needs one '{begin}' line"
        start = text.index(begin) + len(begin) + 1
        stop = text.index(END, start)
        assert text[start:stop] == body + "\n", (
            f"docs/scenarios.md section '{name}' is stale: paste the output of `dcukf estimators --markdown`"
        )


def test_tables_list_every_kind_option_and_link_key():
    est, links = markdown_sections()["estimators"], markdown_sections()["link models"]
    for e in ESTIMATORS:
        assert f"| `{e.kind}` | {e.summary.replace('``', '`')} |" in est
        for p in e.own:
            assert f"| `{e.kind}` | `{p.name}` | {p.type_text()} | {p.default_text()} | {p.valid()} |" in est
    assert "| `hinf` | `theta` | number | required | a number > 0 (inf allowed) |" in est
    assert "| `wac_ukf` | `rounds` | integer | 5 | an integer in [1, 1000] |" in est
    assert "| all | `rule` | string | 'scaled' |" in est
    for e in ESTIMATORS:  # the node group's capability flags of the registry entry
        flags = ", ".join(
            f"{k} = {'yes' if getattr(e, k) else 'no'}"
            for k in ("supports_weights", "supports_restart", "supports_delays")
        )
        assert f"node group: {flags}" in est.split(f"| `{e.kind}` |", 1)[1].split("\n", 1)[0]
    for cls in LINK_MODELS:
        assert f"| `{cls.kind}` |" in links
    assert "| `p` | number | required | a number in [0, 1] |" in links


def test_estimators_command(capsys):
    assert main(["estimators", "--markdown"]) == 0
    assert capsys.readouterr().out == markdown_text() + "\n"
    assert main(["estimators", "hinf"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("hinf: Fixed-attenuation H-infinity information update")
    assert re.search(r"\n    theta +number, default required; valid: a number > 0 \(inf allowed\)", out)
    assert re.search(r"\n    fusion_weights +string, default 'fixed'; valid: 'fixed', 'ci', 'ci_trace'", out)
    assert "knows every sensor model of the network" in out and "link models" not in out
    assert main(["estimators"]) == 0
    out = capsys.readouterr().out
    assert all(f"\n{k}: " in "\n" + out for k in ESTIMATORS.kinds()) and "bernoulli: Each directed link" in out
    assert "fusion-weight rules" in out and "\ninnovation (state + information): " in out
    assert main(["estimators", "hinff"]) == 2
    assert "unknown estimator kind 'hinff'; did you mean 'hinf'?" in capsys.readouterr().err
