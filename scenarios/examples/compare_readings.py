"""Paired comparison of the two comminution readings (per_substep, per_period) of a scenario whose [model] says
``comminution = "per_substep"``: the same runs (truth, initial estimates, measurement noise) under each reading,
each run's steady-state RMSE (t > metrics.steady_after) of one estimator, and the 95 % BCa interval of the
difference of the pooled RMSEs (docs/comminution.md, "The Van der Pol shift").

    python scenarios/examples/compare_readings.py scenarios/examples/vanderpol.toml --runs 50
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from dcukf.cosim.campaign import uncertainty
from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.run.resolve import load_scenario, parse_scenario

READINGS = ("per_substep", "per_period")


def steady_mse(path: Path, reading: str, runs: int, estimator: str) -> np.ndarray:
    """(runs,) each run's mean squared network RMSE over the steady window under ``reading``."""
    base = load_scenario(path)
    text = base.text.replace('comminution = "per_substep"', f'comminution = "{reading}"')
    sc = parse_scenario(text, path)
    if sc.model.comminution != reading:
        raise SystemExit(f'{path}: [model] must say comminution = "per_substep" on one line')
    recs = sorted(run_campaign(sc, overrides={"runs": runs, "log": "none"}, workers=1).records, key=lambda r: r.run)
    if any(bool(r.data[estimator]["flagged"]) for r in recs):
        print(f"warning: {reading}: a run reported a covariance failure", file=sys.stderr)
    rm = np.stack([r.data[estimator]["rmse"] for r in recs])[:, sc.metrics.steady_after + 1 :]
    return np.mean(rm**2, axis=1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--estimator", default="info_diffusion_im")
    args = ap.parse_args(argv)
    path = args.scenario.resolve()
    mse = {r: steady_mse(path, r, args.runs, args.estimator) for r in READINGS}
    a, b = mse["per_substep"], mse["per_period"]
    boot = uncertainty.bootstrap_indices(args.runs, 4000, np.random.SeedSequence(22))
    iv = uncertainty.bootstrap_interval(
        lambda i: np.sqrt(a[i].mean(axis=-1)) - np.sqrt(b[i].mean(axis=-1)), args.runs, boot
    )
    d = np.sqrt(a) - np.sqrt(b)
    for r in READINGS:
        print(f"{r}: pooled RMSE {np.sqrt(mse[r].mean()):.4g}, per-run RMSE sd {np.sqrt(mse[r]).std(ddof=1):.3g}")
    print(
        f"per_substep - per_period: {iv.estimate:.3g} [{iv.lower:.3g}, {iv.upper:.3g}] (95 % {iv.method}, "
        f"{args.runs} paired runs); per-run difference sd {d.std(ddof=1):.3g}, per_substep lower in "
        f"{int((d < 0).sum())}/{args.runs}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
