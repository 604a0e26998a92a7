"""Every built-in scenario with the compiled node-group kernels (the default where they apply) and with the
numpy reference (``DCUKF_KERNEL=numpy``): the estimators that get a compiled kernel are the expected ones (the
others are the numpy groups, said in their ``kernel_note``), and where any does, the whole run (3 s simulated,
power_grid_14 1 s, power_grid_39 0.2 s; 2 runs) gives the same estimates and covariances to 1e-10 relative."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.cosim.config.files import list_builtin
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import load_scenario

RTOL = 1e-10
#: built-in scenario -> the estimators that have a compiled kernel there (linear model and sensors, fixed weights)
FIXED = {"isolated", "state_diffusion", "info_diffusion_dm", "info_diffusion_im", "wac_ukf", "centralized"}
#: (the wac and power-grid twins are nonlinear: their sigma points go through the model in Python and their
#: nonlinear sensors update through the numpy code; NPCC has n = 96 > MAX_N)
COMPILED = {
    "three_inertia_single_rate": FIXED,
    "three_inertia_multirate": FIXED,
    "wac_single_rate": FIXED,
    "wac_multirate": FIXED,
    "power_grid_14": FIXED,
    "power_grid_39": FIXED,
    "three_inertia_ssp": FIXED,
}
DURATION = {"power_grid_14": "1", "power_grid_39": "0.2"}


def run(name: str, kernel: str, monkeypatch, simulate: bool = True):
    """({estimator: its kernel}, the batch result of runs 0 and 1 (None without ``simulate``))."""
    monkeypatch.setenv("DCUKF_KERNEL", kernel)
    sc = load_scenario(name).with_overrides(duration=DURATION.get(name, "3"), runs=2)
    setup = assemble(sc)
    try:
        kernels = {spec.name: spec.build(1) for spec in setup.estimators}
        res = run_batch(setup, [0, 1], log_level="none") if simulate else None
    finally:
        setup.close()
    return kernels, res


@pytest.mark.filterwarnings("ignore::dcukf.cosim.errors.ScenarioWarning")
@pytest.mark.parametrize("name", sorted(n for n, _ in list_builtin()))
def test_builtin_scenario_compiled_equals_numpy(name, monkeypatch):
    expected = COMPILED.get(name, set())
    g_num, r_num = run(name, "numpy", monkeypatch, simulate=bool(expected))
    g_auto, r_auto = run(name, "auto", monkeypatch, simulate=bool(expected))
    assert {g.kernel for g in g_num.values()} == {"numpy"}
    assert {e for e, g in g_auto.items() if g.kernel == "compiled"} == expected
    assert all(g.kernel_note for g in g_auto.values() if g.kernel == "numpy")  # why not compiled, in words
    nonlinear = any(not sm.is_linear for g in g_auto.values() for sm in getattr(g, "sensor_models", {}).values())
    assert all(("not linear" in g.kernel_note) == nonlinear for g in g_auto.values() if g.kernel == "compiled")
    k_auto = {e: g.kernel for e, g in g_auto.items()}
    if not expected:
        return
    for est, ref in r_num.estimates.items():
        got = r_auto.estimates[est]
        np.testing.assert_array_equal(got["diverged"], ref["diverged"], err_msg=f"{name} {est}")
        for key in ("x", "P"):
            a, b = got[key], ref[key]
            if k_auto[est] == "numpy":
                np.testing.assert_array_equal(a, b, err_msg=f"{name} {est} {key}")
                continue
            err = np.abs(a - b).max() / np.abs(b).max()
            assert err <= RTOL, f"{name} {est} {key}: max relative difference {err:.2e}"
