"""The power-grid plants (classical swing equations of the ANDES IEEE 14, IEEE 39 and NPCC cases): the case
data, the twin's equations (equilibrium, matrix form, Jacobian, the invisible common angle) and the FMUs (FMI
2.0 and 3.0 agree with the twin to 1e-9, with each other bit for bit, and refuse a bad inertia)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from dcukf.plants.build import source_hash
from dcukf.plants.errors import FmiCallError
from dcukf.plants.fmi import open_fmu, read_catalogue
from dcukf.plants.power_grid import twin as pg
from dcukf.plants.registry import get_plant
from plants_fmi_helpers import GRID_PLANTS, VERSIONS, instance

MACHINES = {"power_grid_14": 5, "power_grid_39": 10, "power_grid_npcc": 48}
DELTA = 0.02  # s: a PMU reporting rate of 50 frames per second


def x_eq(name: str) -> np.ndarray:
    return np.array([s.default for s in get_plant(name).states])


def pe_pairwise(case: pg.Case, x: np.ndarray) -> np.ndarray:
    """P_e (m,) at one state, summed pair by pair as the textbook writes it (an independent reference)."""
    delta = x[0::2]
    out = np.zeros(case.m)
    for i in range(case.m):
        for j in range(case.m):
            d = delta[i] - delta[j]
            out[i] += case.E[i] * case.E[j] * (case.G[i, j] * np.cos(d) + case.B[i, j] * np.sin(d))
    return out


# ---------------------------------------------------------------------------------------------- case data


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_channel_declarations_agree_with_their_functions(name):
    """Angles and speeds declare their rows (y = row . x exactly), the electrical powers one family whose
    column j is channel h_pe<j+1>: the declarations give the channels' values bit for bit."""
    spec = get_plant(name)
    m = MACHINES[name]
    x = x_eq(name) + 0.2 * np.random.default_rng(1).standard_normal((4, 3, 2 * m))
    fams = {id(c.family) for c in spec.channels if c.family is not None}
    assert len(fams) == 1
    for c in spec.channels:
        ref = c.h(x, spec.default_params())
        if c.name.startswith("h_pe"):
            assert c.row is None and c.family.names[int(c.name[4:]) - 1] == c.name
            np.testing.assert_array_equal(c.family.h(x, None)[..., c.family.names.index(c.name)], ref)
        else:
            assert c.family is None and len(c.row) == 2 * m
            np.testing.assert_array_equal(x @ np.array(c.row), ref)


def test_case_data_come_from_andes_with_the_documented_damping():
    c14 = pg.load_case("ieee14")
    assert c14.source == {
        "package": "andes",
        "version": "2.0.0",
        "case_file": "ieee14/ieee14.json",
        "generator": "plants/power_grid/make_cases.py",
    }
    np.testing.assert_array_equal(c14.M, [8.0, 13.0, 10.0, 10.0, 10.0])  # the case's GENROU inertias
    np.testing.assert_array_equal(c14.D, 0.5 * c14.M)  # the case gives D = 0: we add D = M / 2
    npcc = pg.load_case("npcc")
    assert npcc.m == 48 and pg.load_case("ieee39").m == 10
    assert np.all(npcc.D > 0) and np.all(np.isclose(npcc.D, 0.5 * npcc.M))
    for stem in ("ieee14", "ieee39", "npcc"):
        c = pg.load_case(stem)
        assert c.omega_s == pytest.approx(2 * np.pi * 60.0)
        np.testing.assert_allclose(c.G, c.G.T, atol=1e-12)  # no phase shifters: Y_red is symmetric
        np.testing.assert_allclose(c.B, c.B.T, atol=1e-12)


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_spec_layout(name):
    spec = get_plant(name)
    m = MACHINES[name]
    assert spec.n == 2 * m and spec.inputs == ()
    assert spec.state_names[:4] == ("delta1", "omega1", "delta2", "omega2")
    assert [p.name for p in spec.params][:2] == ["M1", "M2"] and len(spec.params) == 3 * m
    assert spec.channel_names[0] == "h_delta2_1" and spec.channel_names[-1] == f"h_pe{m}"
    assert len(spec.channels) == (m - 1) + m + m


# ---------------------------------------------------------------------------------------------- equations


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_case_state_is_an_equilibrium(name):
    spec = get_plant(name)
    dx = spec.f(x_eq(name), None, None, spec.default_params())
    assert np.abs(dx).max() < 1e-12  # measured: 6e-15 (14), 1.3e-14 (39), 6.6e-14 (npcc)
    # ... and only there: a changed mechanical power accelerates that machine
    p = {**spec.default_params(), "Pm2": spec.default_params()["Pm2"] + 0.1}
    dx = spec.f(x_eq(name), None, None, p)
    assert dx[3] == pytest.approx(spec.f.case.omega_s * 0.1 / p["M2"], rel=1e-9)


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_matrix_form_equals_the_pairwise_sum(name):
    spec = get_plant(name)
    case = spec.f.case
    rng = np.random.default_rng(3)
    X = x_eq(name) + rng.normal(scale=0.8, size=(4, spec.n))
    pe = spec.f.electrical_power(X)
    for k in range(4):
        np.testing.assert_allclose(pe[k], pe_pairwise(case, X[k]), rtol=0, atol=1e-12)
        dx = spec.f(X[k])
        np.testing.assert_array_equal(dx[0::2], X[k, 1::2])
        expected = (case.omega_s * (case.Pm - pe_pairwise(case, X[k])) - case.D * X[k, 1::2]) / case.M
        np.testing.assert_allclose(dx[1::2], expected, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(spec.h([f"h_pe{i + 1}" for i in range(case.m)], X[k]), pe[k], rtol=0, atol=1e-13)
        np.testing.assert_array_equal(spec.h(["h_delta2_1", f"h_omega{case.m}"], X[k]), [X[k, 2] - X[k, 0], X[k, -1]])


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_a_point_gives_the_same_bits_in_any_batch(name):
    """Run k of a campaign is bit-identical whatever its batch size: f of a point must not depend on the
    points computed beside it."""
    spec = get_plant(name)
    rng = np.random.default_rng(8)
    X = x_eq(name) + rng.normal(scale=0.5, size=(7, 193, spec.n))
    batch = spec.f(X, None, None, spec.default_params())
    np.testing.assert_array_equal(spec.f(X[3]), batch[3])
    np.testing.assert_array_equal(spec.f(X[3, 17]), batch[3, 17])
    np.testing.assert_array_equal(spec.f(X.reshape(-1, spec.n)).reshape(X.shape), batch)
    np.testing.assert_array_equal(spec.h(spec.channel_names, X[2, :5])[4], spec.h(spec.channel_names, X[2, 4]))


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_compiled_kernel_equals_the_numpy_reference(name):
    """The numba swing equations (plants/power_grid/compiled.py) against the numpy code to 1e-12 relative, at
    points far from the equilibrium, with and without noise w and with changed parameters; the same bits in any
    batch is test_a_point_gives_the_same_bits_in_any_batch (run on the compiled path where numba imports)."""
    pytest.importorskip("numba")
    spec = get_plant(name)
    assert spec.f.kernel == "auto" and spec.f.compiled() is not None
    ref = pg.SwingEquations(spec.f.case, kernel="numpy")
    assert ref.compiled() is None
    rng = np.random.default_rng(11)
    X = x_eq(name) + rng.normal(scale=1.0, size=(3, 41, spec.n))
    W = rng.normal(size=X.shape)
    p = {**spec.default_params(), "M2": 7.0, "D1": 0.3, "Pm3": 1.1}
    for args in ((X,), (X, None, W), (X, None, None, p), (X[0, 0],)):
        got, want = spec.f(*args), ref(*args)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(
        spec.f.electrical_power(X),
        ref.electrical_power(X),
        rtol=1e-12,
        atol=1e-12 * np.abs(ref.electrical_power(X)).max(),
    )
    with pytest.raises(pg.PlantError, match="kernel = 'fast'.*valid: 'auto', 'numpy'"):
        pg.SwingEquations(spec.f.case, kernel="fast")


def test_environment_selects_the_numpy_reference():
    """DCUKF_KERNEL=numpy: the twin runs its numpy code."""
    code = (
        "import sys; from dcukf.plants.power_grid import twin, compiled; f = twin.spec('power_grid_14').f; "
        "f(f.case.x0); print(f.compiled() is None, compiled.unavailable_reason())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "DCUKF_KERNEL": "numpy"},
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.strip() == "True DCUKF_KERNEL=numpy selects the numpy reference"


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_jacobian_and_modes_at_the_equilibrium(name):
    spec = get_plant(name)
    x0 = x_eq(name)
    J = spec.f.jacobian(x0)
    eps = 1e-6
    numeric = np.stack([(spec.f(x0 + eps * e) - spec.f(x0 - eps * e)) / (2 * eps) for e in np.eye(spec.n)], axis=1)
    np.testing.assert_allclose(J, numeric, rtol=0, atol=1e-7 * np.abs(J).max())
    ev = np.linalg.eigvals(J)
    zero = np.abs(ev) < 1e-8
    assert zero.sum() == 1  # the common angle: the dynamics see only angle differences
    assert np.all(ev[~zero].real < -0.1)  # every other mode is damped (D = M / 2: decay rates >= 0.25 / s)


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_common_angle_is_invisible(name):
    spec = get_plant(name)
    rng = np.random.default_rng(5)
    x = x_eq(name) + rng.normal(scale=0.3, size=spec.n)
    shifted = x.copy()
    shifted[0::2] += 0.7
    np.testing.assert_allclose(spec.f(shifted), spec.f(x), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spec.h(spec.channel_names, shifted), spec.h(spec.channel_names, x), rtol=0, atol=1e-12)


def test_parameter_cache_follows_the_values():
    spec = get_plant("power_grid_14")
    p = spec.default_params()
    x = x_eq("power_grid_14")
    assert np.abs(spec.f(x, None, None, p)).max() < 1e-12
    p["Pm1"] += 0.5  # the same mapping object, changed in place: f must see the new value
    assert spec.f(x, None, None, p)[1] == pytest.approx(spec.f.case.omega_s * 0.5 / 8.0, rel=1e-9)


# ---------------------------------------------------------------------------------------------- FMUs


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", GRID_PLANTS)
def test_fmu_is_valid_and_carries_its_case_table(fmus, name, version):
    assert validate_fmu(str(fmus[(name, version)])) == []
    cat = read_catalogue(fmus[(name, version)])
    m = MACHINES[name]
    assert cat.n_continuous_states == 2 * m
    assert list(cat.names("parameter")) == [p.name for p in get_plant(name).params] + ["max_step"]
    with zipfile.ZipFile(fmus[(name, version)]) as zf:
        header = zf.read("sources/power_grid_case.h").decode()
    assert f"#define PG_M {m} " in header and "andes 2.0.0" in header


def test_build_is_keyed_by_case():
    hashes = {name: source_hash(get_plant(name), 2) for name in GRID_PLANTS}
    assert len(set(hashes.values())) == 3
    spec = get_plant("power_grid_14")
    case = dataclasses.replace(spec.f.case, E=spec.f.case.E * 1.01)  # other network data, same names
    other = dataclasses.replace(spec, generated_sources=lambda: {pg.GENERATED_HEADER: pg.case_header(spec, case)})
    assert source_hash(other, 2) != hashes["power_grid_14"]


def twin_reference(name: str, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The twin integrated by solve_ivp (DOP853, rtol = atol = 1e-12) step by step with held noise: (N+1, n)."""
    spec = get_plant(name)
    p = spec.default_params()
    xs = [x0]
    for k in range(len(w)):
        sol = solve_ivp(
            lambda t, x: spec.f(x, None, w[k], p),
            (k * DELTA, (k + 1) * DELTA),
            xs[-1],
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        xs.append(sol.y[:, -1])
    return np.array(xs)


def run_cs(path, name: str, x0: np.ndarray, w: np.ndarray, start=None) -> np.ndarray:
    spec = get_plant(name)
    with open_fmu(path) as file, file.instantiate("cs") as fmu:
        fmu.initialize(0.0, {**dict(zip(spec.state_names, x0)), **(start or {})})
        states, noise = file.refs(spec.state_names), file.refs(spec.noise_names)
        xs = [fmu.get_reals(states)]
        for k in range(len(w)):
            fmu.set_reals(noise, w[k])
            fmu.do_step(k * DELTA, DELTA)
            xs.append(fmu.get_reals(states))
    return np.array(xs)


def twin_rk4(name: str, x0: np.ndarray, w: np.ndarray, max_step: float = 0.01) -> np.ndarray:
    """The twin integrated by the FMU's own scheme, in numpy: classical RK4 with ceil(DELTA / max_step) equal
    sub-steps per communication step, the noise held: (N+1, n)."""
    f, p = get_plant(name).f, get_plant(name).default_params()
    sub = int(np.ceil(DELTA / max_step * (1.0 - 1e-12)))
    h = DELTA / sub
    xs = [x0]
    for k in range(len(w)):
        x = xs[-1]
        for _ in range(sub):
            k1 = f(x, None, w[k], p)
            k2 = f(x + 0.5 * h * k1, None, w[k], p)
            k3 = f(x + 0.5 * h * k2, None, w[k], p)
            k4 = f(x + h * k3, None, w[k], p)
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("name", GRID_PLANTS)
def test_cs_trajectory_matches_the_twin(unzipped, name):
    spec = get_plant(name)
    rng = np.random.default_rng(20240611)
    steps = 250 if name == "power_grid_npcc" else 500  # 5 s / 10 s
    w = np.zeros((steps, spec.n))
    w[:, 1::2] = rng.normal(scale=0.5, size=(steps, spec.n // 2))  # power fluctuations on the speeds
    x0 = x_eq(name) + np.kron(rng.normal(scale=0.05, size=spec.n // 2), [1.0, 0.0])  # a disturbed start
    a = run_cs(unzipped[(name, 2)], name, x0, w)
    b = run_cs(unzipped[(name, 3)], name, x0, w)
    np.testing.assert_array_equal(a, b)  # same equations, same flags: bit-identical
    same_scheme = twin_rk4(name, x0, w)
    assert np.ptp(same_scheme[:, 1::2], axis=0).min() > 1e-3  # every machine really swings
    err_twin = np.max(np.abs(a - same_scheme))
    assert err_twin < 1e-9  # the FMU and the numpy twin agree (measured: docs/benchmarks.md, B3)
    # against an independent accurate integration of the twin: the RK4 error of the FMU's internal step
    ref = twin_reference(name, x0, w)
    fine = run_cs(unzipped[(name, 2)], name, x0, w, start={"max_step": 5e-4})
    err_fine, err_default = np.max(np.abs(fine - ref)), np.max(np.abs(a - ref))
    assert err_fine < 1e-7
    assert 0.3 < err_default / err_fine / 20.0**4 < 3.0  # the RK4 error shrinks like (sub-step)^4
    print(
        f"{name}: FMU - twin (same RK4) {err_twin:.2g}; vs DOP853: max_step 5e-4 {err_fine:.2g}, 0.01 {err_default:.2g}"
    )


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", GRID_PLANTS)
def test_me_derivatives_and_channels_match_the_twin(unzipped, name, version):
    spec = get_plant(name)
    rng = np.random.default_rng(11)
    params = {p.name: p.default * rng.uniform(0.5, 1.5) for p in spec.params}
    with open_fmu(unzipped[(name, version)]) as file, file.instantiate("me") as fmu:
        fmu.initialize(0.0, params)
        der, channels, noise = (
            file.refs([f"der({s})" for s in spec.state_names]),
            file.refs(spec.channel_names),
            file.refs(spec.noise_names),
        )
        X = x_eq(name) + rng.normal(scale=1.0, size=(20, spec.n))
        W = rng.normal(scale=0.5, size=(20, spec.n))
        dx = fmu.derivatives(X, W, inputs=noise)
        expected = spec.f(X, None, W, params)
        np.testing.assert_allclose(dx, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        y = fmu.outputs(X, channels, W, inputs=noise)
        np.testing.assert_allclose(y, spec.h(spec.channel_names, X, params), rtol=0, atol=1e-12 * np.abs(y).max())


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_refuses_a_non_positive_inertia(unzipped, version):
    with instance(unzipped[("power_grid_39", version)], "cs") as fmu:
        with pytest.raises(FmiCallError, match=r"InitializationMode returned status 3 \(error\): .*M7 must be > 0 s"):
            fmu.initialize(0.0, {"M7": 0.0})
