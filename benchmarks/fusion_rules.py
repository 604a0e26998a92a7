"""Every fusing estimator with every fusion-weight rule it accepts, on a built-in scenario: divergence and
threshold flags, an RMSE, scalars and wall time per estimator.

    python benchmarks/fusion_rules.py RUNS DURATION [SCENARIO]     (default three_inertia_multirate)

The RMSE is over every run, node and tick after 30 % of the run, of the error modulo the scenario's
invisible direction v = (1, 0, 1, 0, 1, 0) / sqrt(3) (three-inertia: the rigid-body mode); 'exceeded' is
the scenario's own error-threshold flag (metrics.diverge_threshold)."""

from __future__ import annotations

import sys
import time
from importlib.resources import files

import numpy as np

from dcukf.blocks.estimators import fusion_acceptance
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import parse_scenario

EXTRA = {
    "subspace": "",
    "state_diffusion": "",
    "info_diffusion": 'mean = "information", ',
    "hinf": "theta = 100.0, ",
    "wac_ukf": "rounds = 5, ",
}


def main(runs: int, duration: str, scenario: str) -> None:
    text = (files("dcukf.scenarios") / f"{scenario}.toml").read_text()
    head, tail = text[: text.index("[[estimators]]")], text[text.index("[metrics]") :]
    est = [
        f'[[estimators]]\nname = "{kind}-{r}"\nkind = "{kind}"\noptions = {{ {EXTRA[kind]}fusion_weights = "{r}" }}\n'
        for kind, rules in fusion_acceptance().items()
        for r in rules
    ]
    setup = assemble(parse_scenario(head + "\n".join(est) + "\n" + tail).with_overrides(runs=runs, duration=duration))
    t = time.time()
    try:
        res = run_batch(setup, list(range(runs)), log_level="none")
    finally:
        setup.close()
    print(f"{scenario}: {runs} runs x {duration} s, {time.time() - t:.1f} s wall")
    v = np.array([1.0, 0, 1, 0, 1, 0]) / np.sqrt(3.0)
    steady = int(0.3 * res.ticks)
    for name, e in res.estimates.items():
        err = e["x"] - res.x_true[:, :, None, :]
        if err.shape[-1] == v.size:
            err = err - (err @ v)[..., None] * v
        rmse = np.sqrt(np.nanmean((err[:, steady:] ** 2).sum(-1)))
        print(
            f"{name:28s} diverged {int(e['diverged'].any(axis=(1, 2)).sum())}/{runs}  exceeded "
            f"{int(e['exceeded'].any(axis=(1, 2)).sum())}/{runs}  rmse {rmse:.4g}  "
            f"scalars/tick {e['scalars'].sum(1).mean():.1f}  wall {res.wall[name]:.2f} s"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], sys.argv[3] if len(sys.argv) > 3 else "three_inertia_multirate")
