"""``dcukf reproduce``: the paper's two numerical studies (section 7) and its 14-bus check of Algorithm 2
(section 5) on our reconstructed benchmarks.

Runs the campaigns (``cosim.campaign.run_campaign`` on the built-in scenarios), reduces their run records to
the paper's figures, checks the paper's qualitative claims against our measured numbers with the criteria of
``claims.toml``, and writes ``report.md``, ``results.json`` and PNG plots into one folder.

- B1 ``wac`` (section 7.1): ``wac_single_rate`` and ``wac_multirate``, 30 runs x 100 steps (Table 2, Figure 2).
- B2 ``three_inertia_multirate`` (section 7.2), 20 runs x 60 s: quotient RMSE of every estimator of the
  scenario, the largest projected covariance eigenvalue over time and the windowed Gramian floor of eq. (17)
  with N = 8 (Figure 3); beyond the paper (issue 13): the same runs with P0 = 0.01 I, and over 300 s with the
  RMSE over the last 60 s, and each linear estimator's error-map spectral radius on the quotient.
- S14 ``power_grid_14_subspace`` (section 5, after Corollary alg2err; placements ours, ``placements.toml``):
  the subspace filter with Step 5 disabled, full and restricted to common coordinates, 20 runs x 10 s per
  placement: observable-subspace error band, λmax(P^ob) and injection runs per placement, rank and mode.

Every RMSE carries a 95 % BCa bootstrap interval over runs, every comparison claim is decided on the paired
interval of the ratio (holds / does not hold / tie), divergent runs have an exact binomial interval, NEES is
reported against its chi-square band; ``--runs K`` raises every campaign's runs.

Both plants are reconstructions (``docs/benchmarks.md``): the report says so. The only typed-in numbers of the
study are the paper's published ones, in ``paper.toml`` (each with where the paper prints it), printed labelled
as the paper's; every other number in the report is computed by the run that writes it.

One job per module: ``study`` (the campaigns and plans, running them), ``reduce`` (records -> per-estimator
figures with intervals), ``settings`` (the settings table), ``criteria`` (the criterion kinds: pure functions on numbers), ``claims`` (claims.toml -> checked
claims), ``claimtext`` (the "ours" text of a claim), ``paper`` (paper.toml), ``report`` / ``results`` /
``plots`` (the outputs), ``provenance`` (the run's context), ``subspace14`` (the S14 placements, reduction and
report section), ``pipeline`` (``reproduce()``, wiring them).
"""

from __future__ import annotations

from dcukf.studies.provenance import git_commit as _git_commit  # noqa: F401 (the name tests/packaging/test_api.py uses)
from dcukf.studies.reproduce.claims import Claim, Claims, ClaimSpec, check_claims, load_claims
from dcukf.studies.reproduce.criteria import KINDS as CRITERION_KINDS
from dcukf.studies.reproduce.paper import load_paper, table2_rows
from dcukf.studies.reproduce.pipeline import reproduce
from dcukf.studies.reproduce.reduce import Campaign, Reduction
from dcukf.studies.reproduce.study import B1_SCENARIOS, B2_SCENARIO, CAMPAIGNS, SPECS, Plan, plans
from dcukf.studies.stats import EstimatorStats

__all__ = [
    "reproduce",
    "Plan",
    "FULL",
    "QUICK",
    "PAPER",
    "CLAIMS",
    "CRITERIA",
    "B1_ROWS",
    "B1_SCENARIOS",
    "B2_SCENARIO",
    "CAMPAIGNS",
    "SPECS",
    "Claim",
    "ClaimSpec",
    "Claims",
    "Campaign",
    "EstimatorStats",
    "Reduction",
    "CRITERION_KINDS",
    "check_claims",
    "load_claims",
    "load_paper",
]

#: the paper's published numbers (the packaged paper.toml)
PAPER = load_paper()
#: the claims and their criteria (the packaged claims.toml)
CLAIMS = load_claims(PAPER)
#: "ordering" and claim id -> criterion text, as printed and stored in results.json
CRITERIA = CLAIMS.criteria()
#: (estimator, the paper's row label) of Table 2
B1_ROWS = table2_rows(PAPER)
FULL, QUICK = plans(PAPER)
