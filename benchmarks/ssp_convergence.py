"""Coupling error of the co-simulated three-inertia drive (SSP system of five FMUs, cosim/core/coupling.py)
against the monolithic three_inertia FMU, as the base period Δ shrinks, for Gauss–Seidel and Jacobi.

    python benchmarks/ssp_convergence.py [--duration 10] [--max-step 0.0005]

Both are stepped at Δ from the same initial state, without noise; every FMU integrates with RK4 at
``--max-step`` inside each step, so what remains is the coupling error. Printed: max over the run of
|x_system - x_monolithic| (over the six states) and the observed order log2(e(Δ) / e(Δ/2)).
"""

from __future__ import annotations

import argparse
import math
from fractions import Fraction

import numpy as np

from dcukf.cosim.core.coupling import SystemPlant, plan_coupling
from dcukf.cosim.core.plant_driver import FmuPlant
from dcukf.plants.build import build_fmu
from dcukf.plants.drive.system import build_system
from dcukf.plants.ssp import read_system

X0 = np.array([[0.3, 0.1, -0.2, 0.4, 0.5, -0.3]])  # th1, omega1, th2, omega2, th3, omega3
DELTAS = (Fraction(1, 10), Fraction(1, 20), Fraction(1, 40), Fraction(1, 80), Fraction(1, 160))


def coupling_error(system, dt: Fraction, algorithm: str, duration: float, max_step: float) -> float:
    mono_states = ["th1", "omega1", "th2", "omega2", "th3", "omega3"]
    with (
        FmuPlant(build_fmu("three_inertia"), 1, dt, states=mono_states, parameters={"max_step": max_step}) as mono,
        SystemPlant(
            system,
            plan_coupling(system, algorithm),
            1,
            dt,
            states=system.states,
            parameters={f"inertia{i}.max_step": max_step for i in (1, 2, 3)},
        ) as sp,
    ):
        mono.reset(X0)
        sp.reset(X0)
        err = 0.0
        for k in range(1, round(duration / dt) + 1):
            mono.step(k, None)
            sp.step(k, None)
            err = max(err, float(np.abs(mono.x - sp.x).max()))
    return err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--max-step", type=float, default=0.0005)
    a = ap.parse_args()
    system = read_system(build_system())
    errs = {
        alg: [coupling_error(system, d, alg, a.duration, a.max_step) for d in DELTAS]
        for alg in ("gauss_seidel", "jacobi")
    }
    print(f"max |x_ssp - x_monolithic| over {a.duration:g} s, x0 = {X0[0].tolist()}, RK4 max_step {a.max_step:g} s")
    print("| Δ [s] | Gauss–Seidel | order | Jacobi | order |")
    print("|---|---|---|---|---|")
    for i, d in enumerate(DELTAS):
        row = [f"{float(d):g}"]
        for alg in ("gauss_seidel", "jacobi"):
            e = errs[alg]
            order = f"{math.log2(e[i - 1] / e[i]):.2f}" if i else "-"
            row += [f"{e[i]:.3e}", order]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
