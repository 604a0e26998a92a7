"""`dcukf reproduce --quick` end to end (through the CLI); the claim checks on synthetic numbers; the data files
(paper.toml: the paper's numbers, claims.toml: the criteria) and what their loaders refuse."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from dcukf.studies import reproduce as rp
from dcukf.commands.cli import main
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.resolve import load_scenario


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduction")
    assert main(["reproduce", "--out", str(out), "--quick", "--workers", "1", "--log", "none"]) == 0
    return out


def _no_nan(token: str):
    raise AssertionError(f"results.json holds the non-JSON constant {token}; NaN must be written as null")


def test_files_exist(quick: Path) -> None:
    for name in ("report.md", "results.json", "b1_rmse.png", "b2_three_inertia.png"):
        path = quick / name
        assert path.is_file() and path.stat().st_size > 0, name
    for png in quick.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
    assert not (quick / "campaigns" / "wac_multirate" / "logs").exists() or not list(
        (quick / "campaigns" / "wac_multirate" / "logs").glob("*.mcap")
    ), "--log none wrote MCAP logs"


def _check_estimator(where: str, d: dict, runs: int) -> None:
    assert d["runs"] == runs, where
    assert 0 <= d["diverged"] <= d["runs"], where
    v = d["steady_state_rmse"]
    if v is None:  # documented NaN: only when every run diverged
        assert d["diverged"] == d["runs"], f"{where}: null RMSE although some run converged"
    else:
        assert math.isfinite(v) and v >= 0, where
        assert d["diverged"] < d["runs"], f"{where}: an RMSE although every run diverged"
    assert math.isfinite(d["scalars_per_node_per_tick"]) and d["scalars_per_node_per_tick"] >= 0, where
    series = [x for x in d["rmse_over_time"] if x is not None]
    assert (len(series) > 0) == (v is not None), where


def test_results_every_estimator(quick: Path) -> None:
    doc = json.loads((quick / "results.json").read_text(), parse_constant=_no_nan)
    assert "RECONSTRUCTION" in doc["disclaimer"]
    assert doc["run"]["plan"] == "quick" and doc["run"]["wall_s"] > 0
    assert doc["run"]["machine"]["cpu_count"] >= 1 and doc["run"]["versions"]["numpy"] == np.__version__
    for regime, scen in rp.B1_SCENARIOS:
        b = doc["b1"][regime]
        assert b["scenario"] == scen and b["ticks"] == 101
        names = {e.name for e in load_scenario(scen).estimators}
        assert set(b["estimators"]) == names
        for n, d in b["estimators"].items():
            _check_estimator(f"b1 {regime} {n}", d, rp.QUICK.b1_runs)
    b2 = doc["b2"]
    names = {e.name for e in load_scenario(rp.B2_SCENARIO).estimators}
    assert set(b2["estimators"]) == names and {"subspace", "hinf"} <= names
    assert b2["ticks"] == 201  # 10 s at 0.05 s, ticks 0..200
    for n, d in b2["estimators"].items():
        _check_estimator(f"b2 {n}", d, rp.QUICK.b2_runs)
    # the Gramian floor is given for the information-diffusion nodes, per node, and not for `centralized`
    for n in ("info_diffusion_dm", "info_diffusion_im"):
        floors = b2["estimators"][n]["gramian_floor_min_over_runs"]
        assert len(floors) == 4
    assert "gramian_floor_min_over_runs" not in b2["estimators"]["centralized"]
    assert "centralized" in b2["gramian_not_computed"]


def test_report_cites_the_paper_by_number_not_by_label(quick: Path) -> None:
    """Numbering of the paper (shared/paper/multirate-dukf.tex): eq:gramian is (17), eq:fusemeana (18),
    eq:fusemeanb (19), ass:hinf Assumption 2, rem:alg1caveat Remark 3, sec:sim section 7."""
    text = (quick / "report.md").read_text()
    for leak in ("fusemeana", "fusemeanb", "eq. (gramian)", "hinfquot", "(section 5)", "section 4.1"):
        assert leak not in text, leak
    assert "one-hop info. diffusion, diffusion mean, eq. (18)" in text
    assert "one-hop info. diffusion, information mean, eq. (19)" in text
    assert "detectability Gramian of eq. (17)" in text and "ones eq. (17) needs" in text
    assert "violates its Assumption 2 (H∞ feasibility" in text and "not by themselves a remedy (Remark 3)" in text
    assert "numerical studies (section 7)" in text.splitlines()[0]


def test_report_table_and_disclaimer(quick: Path) -> None:
    text = (quick / "report.md").read_text()
    doc = json.loads((quick / "results.json").read_text())
    assert "Both benchmarks are reconstructions" in text
    assert "--quick" in text
    assert "| method | single-rate (ours) | single-rate (paper) | multi-rate 3:2 (ours) |" in text
    for name, label in rp.B1_ROWS:
        assert f"| {label} (`{name}`) |" in text
    # numbers in the table are the run's own: each B1 cell equals results.json
    for regime, _ in rp.B1_SCENARIOS:
        for name, d in doc["b1"][regime]["estimators"].items():
            v, iv = d["steady_state_rmse"], d["steady_state_rmse_interval"]
            ci = f" [{iv['lower']:.3g}, {iv['upper']:.3g}]" if iv["lower"] is not None else ""
            cell = (
                f"{v:.3g}{ci} ({d['diverged']}/{d['runs']} div.)"
                if v is not None
                else f"— ({d['diverged']}/{d['runs']} div.)"
            )
            assert cell in text, (regime, name, cell)
            if v is not None and d["runs"] - d["diverged"] >= 2:  # the interval holds the estimate
                assert iv["lower"] <= v <= iv["upper"] and iv["method"] in ("BCa", "percentile")
    # the paper's numbers are printed beside ours
    assert "0.47 [0]" in text and "0.036 [0]" in text and "diverges [30]" in text
    for key in ("seed", "wall time", "os.cpu_count()", "fmpy"):
        assert key in text


def test_claims_follow_the_numbers(quick: Path) -> None:
    doc = json.loads((quick / "results.json").read_text())
    claims = {c["id"]: c for c in doc["claims"]}
    assert set(claims) >= {"B1-1", "B1-5", "B1-6", "B1-7", "B2-1", "B2-4", "B2-6"}
    assert all(c["verdict"] in rp.criteria.VERDICTS for c in claims.values())
    # 3 runs per campaign: no verdict on Monte Carlo numbers (their numbers are still shown), the run-free
    # quantities (communication, error-map radii, Gramian floors, covariances) are decided
    assert (
        claims["B1-6"]["verdict"] == "too few runs to decide"
        and "(from 3 runs; a verdict needs at least 10)" in claims["B1-6"]["ours"]
    )
    spec = {c.id: c for c in rp.CLAIMS.specs}
    for cid, c in claims.items():
        run_free = spec[cid].quantity in rp.criteria.RUN_FREE_QUANTITIES
        assert (c["verdict"] == "too few runs to decide") == (not run_free), cid
    # the criterion texts follow the plan that ran (15 s, its last 5 s), not the paper's 300 s
    assert "last 5 s of 15 s" in claims["B2-1l"]["criterion"] and "300 s" not in claims["B2-8"]["criterion"]
    assert "is the smallest of isolated, state_diffusion and state_diffusion_ci" in claims["B2-8"]["criterion"]
    text = (quick / "report.md").read_text()
    for c in claims.values():
        assert f"**{c['id']}**" in text and f"**{c['verdict']}**" in text
        assert f"| {c['id']} | {c['verdict']} |" in text  # the verdict table


def test_settings_radii_and_supplementary_rows(quick: Path) -> None:
    doc = json.loads((quick / "results.json").read_text())
    text = (quick / "report.md").read_text()
    rows = {r["campaign"]: r for r in doc["settings"]}
    assert list(rows) == [s.key for s in (*rp.SPECS, *rp.study.S14_SPECS)]
    assert rows["b2.p0_small"]["P0"] == "0.01 I" and rows["b2"]["P0"] == "I"
    assert rows["b2.long"]["horizon_s"] == rp.QUICK.b2_long_s and "the last 5 s" in rows["b2.long"]["window"]
    assert "α = 1, β = 0, κ = -3" in rows["b2"]["sigma_rule"] and "exact ZOH" in rows["b2"]["Q"]
    assert "| campaign | scenario | estimators | m and the prediction |" in text
    # every linear estimator of b2 has an error-map radius, printed in the B2 table and its own table
    radii = {r["name"]: r for r in doc["error_map_radii"]}
    assert set(radii) == set(doc["b2"]["estimators"])
    assert radii["isolated"]["per_tick"] == pytest.approx(1.0, abs=1e-5)
    assert 0.95 < radii["state_diffusion"]["per_tick"] < 1.0
    assert f"| `state_diffusion` | {radii['state_diffusion']['per_tick']:.6f} |" in text
    sup = doc["b2_supplementary"]
    assert set(sup) == {"b2.p0_small", "b2.long"}
    assert set(sup["b2.long"]["estimators"]) == set(rp.study.LONG_ESTIMATORS)
    for d in sup["b2.long"]["estimators"].values():
        assert d["diverged"] <= d["diverged_by_the_paper_rule"]  # the window rule is never stricter
    # NEES with its band for every estimator that has a converged run
    for d in doc["b1"]["single_rate"]["estimators"].values():
        if d["runs"] - d["diverged"] >= 2:
            lo, hi = d["nees_band"]
            assert d["nees_dof"] == 2 and 0 < lo < 2 < hi and d["mean_nees"]["estimate"] > 0
            # the band of the grand mean (R T N samples) is narrower than the per-tick band (R samples)
            mlo, mhi = d["nees_mean_band"]
            assert lo < mlo < 2 < mhi < hi
            assert sum(d["nees_runs_below_in_above"]) == pytest.approx(1.0)
            share = d["nees_share_below_in_above"]
            if share[2] > 0.5:
                assert d["nees_reading"] == "overconfident"
            assert d["nees_reading"] in ("overconfident", "conservative", "consistent") or d["nees_reading"].startswith(
                "inconsistent"
            )
    assert "χ² 95 % band of the mean" in text and "at the band edge" not in text
    assert (quick / "b2_settings.png").is_file()


def test_b1_comminution_rows(quick: Path) -> None:
    """The pendulum study at m = 1 (the scenarios) and m = 4 in both readings: the same runs (seeds), every
    Table 2 estimator, a row each in report.md, the reading in the settings table and results.json."""
    doc = json.loads((quick / "results.json").read_text())
    text = (quick / "report.md").read_text()
    com = doc["b1_comminution"]
    assert set(com) == set(rp.study.B1C_KEYS.values())
    rows = {r["campaign"]: r for r in doc["settings"]}
    for (regime, reading), key in rp.study.B1C_KEYS.items():
        c = com[key]
        assert (c["substeps"], c["comminution"]) == (rp.study.B1_SUBSTEPS, reading)
        assert set(c["estimators"]) == {n for n, _ in rp.B1_ROWS}
        assert rows[key]["seed"] == rows[f"b1.{regime}"]["seed"] and rows[key]["runs"] == rows[f"b1.{regime}"]["runs"]
        assert rows[key]["comminution"].startswith(f"m = 4, {reading}")
        # the readings really differ at m = 4 (and from m = 1): not the same numbers relabelled
        other = com[rp.study.B1C_KEYS[regime, "per_period" if reading == "per_substep" else "per_substep"]]
        a, b = c["estimators"]["info_diffusion_im"], other["estimators"]["info_diffusion_im"]
        assert a["steady_state_rmse"] != b["steady_state_rmse"]
    assert "both readings are the same computation" in rows["b1.single_rate"]["comminution"]
    assert "### B1 with the comminuted prediction: m = 1 and m = 4 sub-steps per base period" in text
    assert "| method | single-rate m = 1 | m = 4 per_substep | m = 4 per_period | multi-rate m = 1 |" in text
    for name, _ in rp.B1_ROWS:
        assert re.search(rf"^\| `{name}` \| [^|]*div\.\) \|( [^|]*div\.\) \|){{5}}$", text, re.M), name


def test_settings_state_the_subspace_reading() -> None:
    """The Settings row of a campaign with ``subspace`` at m > 1 says which reading it ran in its reduced
    coordinates (issue 22: it ran per period whatever the scenario said, and the row claimed Appendix A)."""
    from types import SimpleNamespace
    from dcukf.studies.reproduce.settings import comminution_reading

    for reading, says in (
        ("per_substep", "fresh reduced sigma points every sub-step"),
        ("per_period", "reduced points carried through the period"),
    ):
        model = SimpleNamespace(substeps=2, comminution=reading, kind="fmu")
        text = comminution_reading(model, {"subspace", "isolated"})
        assert text.startswith(f"m = 2, {reading}") and "; subspace: " in text and says in text
        assert "subspace" not in comminution_reading(model, {"isolated"})
    assert "subspace" not in comminution_reading(
        SimpleNamespace(substeps=1, comminution="per_substep", kind="fmu"), {"subspace"}
    )


def test_model_variant_text_sets_the_model_keys() -> None:
    text = load_scenario("wac_multirate").text
    var = rp.study.model_variant_text(text, 4, "per_period", "wac_multirate")
    from dcukf.cosim.run.resolve import parse_scenario

    sc = parse_scenario(var)
    assert (sc.model.substeps, sc.model.comminution) == (4, "per_period")
    assert var.count("substeps =") == 1 and var.count("comminution =") == 1
    again = parse_scenario(rp.study.model_variant_text(var, 2, "per_substep", "x"))
    assert (again.model.substeps, again.model.comminution) == (2, "per_substep")
    with pytest.raises(CosimError, match="no \\[model\\] table"):
        rp.study.model_variant_text("name = 'x'\n", 4, "per_period", "x")


# ------------------------------------------------------------------------- claim logic on synthetic numbers
def _stats(
    name: str,
    rmse: float,
    diverged: int = 0,
    runs: int = 30,
    comm: float = 5.0,
    eig_final: float = 1e-4,
    floor: np.ndarray | None = None,
    nees: float = 1.8,
    radius: float = float("nan"),
) -> rp.EstimatorStats:
    from dcukf.cosim.campaign.uncertainty import Interval

    T = 30
    eig = np.geomspace(1.0, eig_final, T) if math.isfinite(eig_final) else np.full(T, np.nan)
    return rp.EstimatorStats(
        name=name,
        kind=name,
        runs=runs,
        diverged=diverged,
        steady_state_rmse=rmse,
        median_run_rmse=rmse,
        scalars_per_node_per_tick=comm,
        rmse_over_time=np.full(T, rmse),
        eig_median=eig,
        filter_wall_s=0.0,
        gramian_floor=floor,
        nodes=[1, 2, 3, 4],
        nees_ci=Interval(nees, 0.9 * nees, 1.1 * nees, "BCa", 2000),
        nees_band=(1.2, 2.9),
        nees_mean_band=(1.9, 2.1),
        error_map_radius=radius,
    )


def _synthetic(
    im_multirate_diverged: int,
    floor_node4: float,
    dm_rmse: float,
    claims: rp.Claims | None = None,
    wac_nees: float = 5.0,
    sd_radius: float = 1.0,
):
    nan = float("nan")
    sr = {
        n: _stats(n, v, comm=c)
        for n, v, c in (
            ("isolated", 0.5, 0),
            ("state_diffusion", 0.9, 2),
            ("wac_ukf", 0.7, 25),
            ("info_diffusion_dm", 0.9, 5),
            ("info_diffusion_im", 0.4, 5),
            ("centralized", 0.6, 0),
        )
    }
    mr = {n: _stats(n, nan, diverged=30) for n in ("isolated", "state_diffusion", "info_diffusion_dm")}
    mr["wac_ukf"] = _stats("wac_ukf", 0.05, nees=wac_nees)
    mr["info_diffusion_im"] = _stats(
        "info_diffusion_im", 0.03 if im_multirate_diverged < 30 else nan, diverged=im_multirate_diverged, nees=0.8
    )
    mr["centralized"] = _stats("centralized", 0.02)
    floor = np.array([1.0, 2.0, 3.0, floor_node4])
    b2 = {
        "isolated": _stats("isolated", 0.4, eig_final=0.9),
        "state_diffusion": _stats("state_diffusion", 0.7, eig_final=0.8, radius=sd_radius),
        "state_diffusion_ci": _stats("state_diffusion_ci", 0.6, eig_final=0.5, radius=sd_radius),
        "info_diffusion_dm": _stats("info_diffusion_dm", dm_rmse, floor=floor),
        "info_diffusion_im": _stats("info_diffusion_im", 0.03, floor=floor),
    }
    p0 = {
        n: _stats(n, v)
        for n, v in (
            ("isolated", 0.5),
            ("state_diffusion", 0.6),
            ("info_diffusion_dm", 0.05),
            ("info_diffusion_im", 0.03),
        )
    }
    long = {
        n: _stats(n, v)
        for n, v in (
            ("isolated", 0.3),
            ("state_diffusion", 0.9),
            ("state_diffusion_ci", 0.8),
            ("info_diffusion_im", 0.01),
        )
    }
    return rp.check_claims(
        claims or rp.CLAIMS,
        {
            "b1.single_rate": rp.Campaign(sr, 1.0),
            "b1.multirate": rp.Campaign(mr, 1.0),
            "b2": rp.Campaign(b2, 1.0),
            "b2.p0_small": rp.Campaign(p0, 1.0),
            "b2.long": rp.Campaign(long, 1.0),
        },
    )


def test_claim_verdicts_flip_with_the_numbers() -> None:
    good = {c.id: c.verdict for c in _synthetic(0, 0.5, 0.04)}
    assert set(good) >= {"B1-8", "B1-9", "B2-1p", "B2-1l", "B2-8", "B2-9"}
    # wac_ukf converges under 3:2 here (a NEES needs converged runs), so B1-5 (it diverges in every run) fails
    assert good.pop("B1-5") == "does not hold"
    assert all(v == "holds" for v in good.values()), good
    bad = {c.id: c.verdict for c in _synthetic(3, 5.0, 0.2, wac_nees=0.5, sd_radius=0.992)}
    assert bad["B1-6"] == "does not hold"  # the information mean diverged in some multi-rate run
    assert bad["B2-7"] == "does not hold"  # the floor moved from node 4 to node 1
    assert bad["B2-1"] == "does not hold"  # 0.2 x 5 > 0.4
    assert bad["B2-2"] == "holds"  # 0.03 <= 0.2
    assert bad["B1-8"] == "does not hold"  # NEES interval [0.45, 0.55] below the band: not overconfident
    assert bad["B2-9"] == "does not hold"  # radius 0.992 < 1: asymptotically stable
    none = {c.id: c.verdict for c in _synthetic(30, 0.5, 0.04)}
    assert none["B1-7"] == "not decidable"  # no multi-rate RMSE of the information mean
    edge = {c.id: c.verdict for c in _synthetic(0, 0.5, 0.04, wac_nees=2.0)}
    assert edge["B1-8"] == "tie"  # [1.8, 2.2] straddles the upper edge 2.1 of the band of the mean
    above = {c.id: c.verdict for c in _synthetic(0, 0.5, 0.04, wac_nees=2.8)}
    assert above["B1-8"] == "holds"  # [2.52, 3.08]: inside the per-tick band, above the mean's


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(CosimError, match="log level"):
        rp.reproduce(tmp_path, quick=True, log="everything")
    with pytest.raises(CosimError, match="workers"):
        rp.reproduce(tmp_path, quick=True, workers=0)


# ------------------------------------------------------------------------------------------ the data files
PACKAGE = Path(rp.__file__).parent
#: the paper beside the checkout (`../shared/paper/`, as on the developers' machines and in CI)
PAPER_TEX = Path(
    os.environ.get("DCUKF_PAPER_TEX", Path(__file__).resolve().parents[4] / "shared" / "paper" / "multirate-dukf.tex")
)


def _tables(d: dict, path: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            if "source" in v:
                yield f"{path}{k}", v
            yield from _tables(v, f"{path}{k}.")


def test_every_paper_number_names_its_place_in_the_paper() -> None:
    tables = dict(_tables(rp.PAPER))
    assert {
        "b1.protocol",
        "b1.table2",
        "b1.factor_of_centralized",
        "b2.protocol",
        "b2.quotient_rmse",
        "b2.projected_covariance",
        "b2.gramian_floor",
    } <= set(tables)
    for name, t in tables.items():
        assert re.search(
            r"\b(Table|Figure) \d|section 7\.[12]\b|section 5, paragraph after Corollary 1", t["source"]
        ), (name, t["source"])
    # no number outside a table with a source
    covered = {id(v) for t in tables.values() for v in _leaves(t)}
    assert all(id(v) in covered for v in _leaves(rp.PAPER)), "a number of paper.toml has no source"


def _leaves(d):
    for v in d.values():
        if isinstance(v, dict):
            yield from _leaves(v)
        elif not isinstance(v, str):
            yield v


@pytest.mark.skipif(not PAPER_TEX.is_file(), reason=f"the paper's LaTeX source is not at {PAPER_TEX}")
def test_paper_numbers_are_the_tex_ones() -> None:
    tex = PAPER_TEX.read_text(encoding="utf-8")
    body = tex[tex.index(r"\label{tab:bench}") : tex.index(r"\end{tabular}", tex.index(r"\label{tab:bench}"))]
    lines = [ln for ln in body.splitlines() if ln.count("&") == 3 and "single-rate" not in ln]
    rows = rp.PAPER["b1"]["table2"]["rows"]
    assert len(lines) == len(rows)

    def cell(text: str):
        m = re.search(r"(?:\\textbf\{)?([\d.]+|---)\}?\s*\[(\d+)\]", text)
        return (None if m.group(1) == "---" else float(m.group(1))), int(m.group(2))

    for line, (name, row) in zip(lines, rows.items()):
        _, sr, mr, comm = (c.strip(" \\") for c in line.split("&"))
        for got, rate in ((cell(sr), "single_rate"), (cell(mr), "multirate")):
            assert got == (row[rate].get("rmse"), row[rate]["divergent"]), (name, rate, line)
        assert (None if comm == "---" else float(comm)) == row.get("comm"), (name, line)
    sim = tex[tex.index(r"\section{Numerical Studies}") : tex.index(r"\section{Conclusion}")]
    for phrase in (
        "$100$ steps, and $30$ runs",
        "$20$ runs of $60$ s",
        "within a factor $2.3$ of centralized",
        "$0.41$ for isolated filters and $0.67$ for state-only averaging, but $0.042/0.036$",
        "contracts from $1$ to $10^{-3}$",
        "$N=8$ gives a network-wide projected eigenvalue floor "
        r"$1.3\times10^{-4}$, attained at node 4",
    ):
        assert phrase in sim, phrase
    p1, p2 = rp.PAPER["b1"], rp.PAPER["b2"]
    assert (p1["protocol"]["steps"], p1["protocol"]["runs"], p1["factor_of_centralized"]["value"]) == (100, 30, 2.3)
    assert (p2["protocol"]["runs"], p2["protocol"]["duration_s"]) == (20, 60)
    assert p2["quotient_rmse"]["values"] == {
        "isolated": 0.41,
        "state_diffusion": 0.67,
        "info_diffusion_dm": 0.042,
        "info_diffusion_im": 0.036,
    }
    assert (p2["projected_covariance"]["from"], p2["projected_covariance"]["to"]) == (1.0, 1e-3)
    assert (p2["gramian_floor"]["value"], p2["gramian_floor"]["node"], p2["gramian_floor"]["window"]) == (1.3e-4, 4, 8)
    # the 14-bus check of Algorithm 2 (section 5, after Corollary alg2err)
    check = tex[tex.index("A direct numerical check on a 14-bus test network") :]
    check = check[: check.index("left for future work")]
    for phrase in (
        r"within $0.035$--$0.092\,$rad across all ranks and seeds",
        r"$\lambda_{\max}(\mathcal P^{ob})\approx1$",
        "one run exhibits the injection",
        r"exceeds $10^{3}\,$rad",
        r"$\lambda_{\max}(\mathcal P^{ob})=1.08$",
    ):
        assert phrase in check, phrase
    s14 = rp.PAPER["s14"]
    assert (s14["band"]["lo"], s14["band"]["hi"], s14["lambda_none"]) == (0.035, 0.092, 1.0)
    assert (s14["injection"]["runs"], s14["injection"]["error"], s14["injection"]["lambda_max"]) == (1, 1e3, 1.08)


def test_every_criterion_kind_is_documented_and_described() -> None:
    from dcukf.studies.reproduce.claimtext import DESCRIBE

    header = (PACKAGE / "claims.toml").read_text(encoding="utf-8").split("ordering =")[0]
    for kind in rp.CRITERION_KINDS.kinds():
        assert kind in DESCRIBE, kind
        assert re.search(rf"^#\s+{kind}\s", header, re.M), f"claims.toml does not document the kind '{kind}'"


def _edited_claims(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    text = (PACKAGE / "claims.toml").read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "claims.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_criterion_changes_in_claims_toml_without_code(tmp_path: Path) -> None:
    base = {c.id: c for c in _synthetic(0, 0.5, 0.04)}
    assert base["B2-1"].verdict == "holds" and base["B1-7"].verdict == "holds"  # 0.04 x 5 <= 0.4; 0.03/0.02
    edited = rp.load_claims(
        rp.PAPER,
        _edited_claims(
            tmp_path,
            ("factor = 5.0", "factor = 20.0"),
            ('threshold = { paper = "b1.factor_of_centralized.value" }', "threshold = 1.2"),
        ),
    )
    got = {c.id: c for c in _synthetic(0, 0.5, 0.04, claims=edited)}
    assert got["B2-1"].verdict == "does not hold" and "quotient RMSE x 20 <=" in got["B2-1"].criterion
    assert got["B1-7"].verdict == "does not hold" and got["B1-7"].criterion.endswith(
        "interval of the ratio lies below 1.2."
    )
    assert got["B1-7"].claim.endswith("within a factor 1.2 of centralized")
    assert edited.criteria()["B2-1"] == got["B2-1"].criterion
    # a number shared by reference follows its source claim
    shared = rp.load_claims(rp.PAPER, _edited_claims(tmp_path, ("orders = 2.5", "orders = 5.0")))
    spec = {s.id: s for s in shared.specs}
    assert spec["B2-4"].params["orders"] == spec["B2-5"].params["orders"] == 5.0


@pytest.mark.parametrize(
    "edit,message",
    [
        (
            ('kind = "smallest"', 'kind = "smalest"'),
            r"claim 'B1-1': check.kind: unknown claim criterion kind 'smalest'; "
            r"did you mean 'smallest'\?",
        ),
        (("lo = 0.19", "low = 0.19"), r"claim 'B1-2': check.low: unknown key of a 'ratio_within' check 'low'"),
        (
            ('quantity = "scalars_per_node_per_tick"', 'quantity = "comm"'),
            r"claim 'B1-2': check.quantity: unknown quantity of a 'ratio_within' check 'comm'.*valid: steady_state_rmse",
        ),
        (('campaign = "b2"', 'campaign = "b3"'), r"claim 'B2-1': check.campaign: unknown campaign 'b3'"),
        (
            ('threshold = { paper = "b1.factor_of_centralized.value" }', 'threshold = { paper = "b1.factor.value" }'),
            r"claim 'B1-7': check.threshold: paper.toml: 'b1.factor.value': unknown key under b1 'factor'",
        ),
        (('fraction = { same_as = "B2-3a" }', 'fraction = { same_as = "B2-3b" }'), r"refers back to itself"),
        (("factor = 5.0", 'factor = "five"'), r"claim 'B2-1': check.factor: expected a number"),
        (
            ('{paper.b2.gramian_floor.value:g}"\n', '{paper.b2.gramian_floor.valu:g}"\n'),
            r"claim 'B2-6': paper: 'paper.b2.gramian_floor.valu': unknown key under paper.b2.gramian_floor 'valu'",
        ),
        (('id = "B1-2"', 'id = "B1-1"'), r"the id 'B1-1' is used twice"),
        (('among = ["state_diffusion",', "among = [1,"), r"claim 'B1-1': check.among: expected a non-empty array"),
    ],
)
def test_bad_claims_files_are_refused_with_the_place(tmp_path: Path, edit, message) -> None:
    path = _edited_claims(tmp_path, edit)
    with pytest.raises(CosimError, match=message) as err:
        rp.load_claims(rp.PAPER, path)
    assert str(err.value).startswith(str(path))


def test_a_claim_on_a_missing_estimator_fails_before_running(tmp_path: Path) -> None:
    from dcukf.studies.reproduce.pipeline import check_estimators

    claims = rp.load_claims(rp.PAPER, _edited_claims(tmp_path, ('b = "wac_ukf"', 'b = "wac_ukff"')))
    with pytest.raises(CosimError, match=r"claim 'B1-2'.*unknown estimator 'wac_ukff'; did you mean 'wac_ukf'"):
        check_estimators(claims, [n for n, _ in rp.B1_ROWS])
    check_estimators(rp.CLAIMS, [n for n, _ in rp.B1_ROWS])  # the shipped claims name existing estimators


def test_optional_claims_are_left_out_and_others_are_errors() -> None:
    claims = {c.id for c in _synthetic(0, 0.5, 0.04)}
    assert {"B2-5", "B2-6", "B2-7"} <= claims
    sr = {n: _stats(n, 0.5) for n, _ in rp.B1_ROWS}
    b2 = {n: _stats(n, 0.1) for n in ("isolated", "state_diffusion", "info_diffusion_dm", "info_diffusion_im")}
    extra = {
        "b2.p0_small": rp.Campaign(dict(b2), 1.0),
        "b2.long": rp.Campaign({**b2, "state_diffusion_ci": _stats("state_diffusion_ci", 0.1)}, 1.0),
    }
    camps = {
        "b1.single_rate": rp.Campaign(sr, 1.0),
        "b1.multirate": rp.Campaign(dict(sr), 1.0),
        "b2": rp.Campaign(b2, 1.0),
        **extra,
    }  # b2: no state_diffusion_ci, no Gramian floors
    got = {c.id for c in rp.check_claims(rp.CLAIMS, camps)}
    assert not got & {"B2-5", "B2-6", "B2-7", "B2-9"} and "B2-4" in got
    del b2["isolated"]
    with pytest.raises(CosimError, match=r"claim 'B2-1' needs 'isolated' \(not in the campaign\)"):
        rp.check_claims(rp.CLAIMS, camps)


def test_bad_paper_file_is_refused(tmp_path: Path) -> None:
    text = (PACKAGE / "paper.toml").read_text(encoding="utf-8")
    path = tmp_path / "paper.toml"
    path.write_text(text.replace("node = 4", 'node = "four"'), encoding="utf-8")
    with pytest.raises(CosimError, match=r"paper.toml: 'b2.gramian_floor.node' must be an integer"):
        rp.load_paper(path)
    path.write_text(text.replace('source = "Table 2 (section 7.1)"\n', ""), encoding="utf-8")
    with pytest.raises(CosimError, match=r"table 'b1.table2' lacks 'source'"):
        rp.load_paper(path)
    path.write_text(text.replace("[b1.protocol]", "[b1.protocol"), encoding="utf-8")
    with pytest.raises(CosimError, match=r"paper.toml: not valid TOML"):
        rp.load_paper(path)


def test_criteria_are_pure_functions_of_numbers() -> None:
    from dcukf.studies.reproduce.criteria import KINDS, Operand

    nan = float("nan")

    def op(v, d=0, r=3):
        return Operand("e", v, d, r, (1, 2, 3))

    ratio = KINDS.get("ratio_within").check
    assert ratio({"a": op(5.0), "b": op(25.0)}, {"lo": 0.19, "hi": 0.21}, 1.0).verdict == "holds"
    assert ratio({"a": op(5.0), "b": op(0.0)}, {"lo": 0.19, "hi": 0.21}, 1.0).verdict == "not decidable"
    less = KINDS.get("less_than").check
    assert less({"a": op(1.0), "b": op(nan)}, {}, 1.0).verdict == "holds"  # all-divergent counts as +inf
    assert less({"a": op(nan), "b": op(nan)}, {}, 1.0).verdict == "not decidable"
    contract = KINDS.get("contracts_orders").check
    out = contract({"estimators": (op(1e-3), op(1e-2))}, {"orders": 2.5}, 1.0)
    assert out.verdict == "does not hold" and out.derived["orders"] == pytest.approx([3.0, 2.0])
    miss = KINDS.get("misses_contraction").check
    assert miss({"a": op(nan, d=3, r=3)}, {"orders": 2.5}, 1.0).verdict == "holds"
    assert miss({"a": op(nan, d=1, r=3)}, {"orders": 2.5}, 1.0).verdict == "not decidable"
    argmin = KINDS.get("argmin_node").check
    out = argmin({"a": op(np.array([3.0, nan, 1.0]))}, {"node": 3}, 1.0)
    assert out.verdict == "holds" and out.derived == {"node": 3, "min": 1.0}


def test_templates_join_lists_and_name_missing_keys() -> None:
    from dcukf.studies.reproduce.data import fill

    ns = {"e": ["a", "b", "c"], "x": 0.5, "paper": {"t": {"v": 4}}}
    assert fill("{e} | {e:and} | {x:g} | {paper.t.v}", ns, "here") == "a, b, c | a, b and c | 0.5 | 4"
    with pytest.raises(CosimError, match=r"^here: 'paper.t.w': unknown key under paper.t 'w'"):
        fill("{paper.t.w}", ns, "here")
    with pytest.raises(CosimError, match=r"^here: not a valid template"):
        fill("{x", ns, "here")


def test_supplementary_campaigns_share_the_runs(quick: Path) -> None:
    """Run k of b2.long is run k of b2 continued: the same truth and noise, so the same errors up to b2's end;
    b2.p0_small differs by P0, so its errors differ."""
    from dcukf.cosim.campaign.engines import RunRecord

    a = RunRecord.load(quick / "campaigns" / "b2" / "records" / "run0001.npz")
    b = RunRecord.load(quick / "campaigns" / "b2.long" / "records" / "run0001.npz")
    T = a.data["isolated"]["rmse"].size
    for name in rp.study.LONG_ESTIMATORS:
        np.testing.assert_allclose(b.data[name]["rmse"][:T], a.data[name]["rmse"], rtol=1e-9, atol=1e-12)
    c = RunRecord.load(quick / "campaigns" / "b2.p0_small" / "records" / "run0001.npz")
    k = min(c.data["isolated"]["rmse"].size, T)
    assert not np.allclose(c.data["isolated"]["rmse"][:k], a.data["isolated"]["rmse"][:k])


def test_the_14_bus_subspace_section(quick: Path) -> None:
    """The quick reproduction writes the S14 study: ranks per placement, one row per placement, rank and mode
    with the error band, λmax(P^ob) and injection runs beside the paper's figures, the S14 claims with
    verdicts, its settings rows and its results.json cells."""
    report = (quick / "report.md").read_text(encoding="utf-8")
    assert "## S14: the 14-bus check of Algorithm 2" in report and "**Our reconstruction.**" in report
    sec = report[report.index("## S14") : report.index("## Which of the paper's claims")]
    for place, ranks in (
        ("mixed", "1: 9, 2: 9, 3: 9, 4: 9, 5: 9, 6: 8, 7: 8, 8: 8"),
        ("speed", "8: 9"),
        ("no_speed", "1: 8"),
        ("pmu_all", "8: 9"),
    ):
        assert re.search(rf"^\| {place}: .*\| 3 x 4 \| .*{ranks}", sec, re.M), place
    rows = re.findall(r"^\| (mixed|speed|no_speed|pmu_all) \| (\d) \| [\d, ]+ \| (none|full|common) \| ", sec, re.M)
    assert len(rows) == 3 * (2 + 1 + 1 + 1) and {r[2] for r in rows} == {"none", "full", "common"}
    assert "0.035-0.092 rad across all ranks and seeds" in sec and "λmax(P^ob) = 1.08" in sec
    assert re.search(r"\| \d+/3 \[0, 0\.\d+\] \|", sec)  # injection runs with their interval
    for cid in ("S14-1", "S14-2", "S14-3", "S14-4", "S14-5", "S14-6"):
        assert re.search(rf"^\| {cid} \| too few runs to decide \|$", report, re.M), cid  # 3 runs
    # the corollary's quantities per cell: span-compatible pairs, kappa_2, 1 - rho, kappa_2 rho, runs with (ii)
    assert "| placement | rank | mode | span-compatible pairs | κ₂ range | 1 - ρ̂ range | κ₂ρ̂ range |" in sec
    comp = dict(
        ((p, r, m), (int(a), int(b)))
        for p, r, m, a, b in re.findall(
            r"^\| (mixed|speed|no_speed|pmu_all) \| (\d) \| (none|full|common) \| (\d+)/(\d+) \| ", sec, re.M
        )
    )
    assert len(comp) == len(rows)
    assert comp["speed", "9", "full"][0] == comp["speed", "9", "full"][1]  # equal spans
    assert comp["no_speed", "8", "full"][0] == comp["no_speed", "8", "full"][1]
    assert comp["mixed", "9", "full"][0] < comp["mixed", "9", "full"][1]  # rank 9 listens to rank 8
    # the corollary's reading per diffusing cell: the three regimes of issue 22
    reading = dict(
        ((p, r, m), t)
        for p, r, m, t in re.findall(
            r"^\| (mixed|speed|no_speed|pmu_all) \| (\d) \| (full|common) \| .* \| ([^|]+) \|$", sec, re.M
        )
    )
    assert reading["pmu_all", "9", "full"].startswith("(a) both hypotheses hold: bound holds")
    assert reading["mixed", "9", "full"].startswith("(b) spans incompatible")
    assert reading["speed", "9", "full"].startswith("(c) spans compatible, κ₂ρ̂ >= 1")
    assert all(len(c["runaway_per_run"]) == 3 for c in json.loads((quick / "results.json").read_text())["s14"]["cells"])
    notes = report[report.index("## Notes") :]
    assert "14-bus subspace check, mode none" in notes and "paper: 0.035-0.092 rad" in notes
    res = json.loads((quick / "results.json").read_text(), parse_constant=_no_nan)
    cells = res["s14"]["cells"]
    assert len(cells) == len(rows) and all(len(c["rmse_per_run"]) == 3 for c in cells)
    for c in cells:
        kr = np.array(c["kappa2_rho_per_run"], dtype=float)
        bound = np.array(c["kappa2_per_run"], dtype=float) * np.array(c["rho_hat_per_run"], dtype=float)
        assert np.all((kr > 0) & (kr <= bound * (1 + 1e-12)))  # max of the products <= product of the maxima
        assert len(c["corollary_ii_hypotheses_per_run"]) == 3
    assert res["s14"]["ranks"]["speed"] == {str(v): 9 for v in range(1, 9)}
    keys = [r["campaign"] for r in res["settings"]]
    assert {"s14.mixed", "s14.speed", "s14.no_speed", "s14.pmu_all"} <= set(keys)
