"""The FMUs compute what the numpy twins compute: CS trajectories, ME derivatives, FMI 2.0 == FMI 3.0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dcukf.plants.errors import FmiCallError, PlantError
from dcukf.plants.fmi import open_fmu
from dcukf.plants.registry import get_plant
from plants_fmi_helpers import PLANTS, VERSIONS, instance

# Base periods of the benchmarks (docs/benchmarks.md) and a 20 s horizon.
DELTA = {"wac": 0.1, "three_inertia": 0.05}
HORIZON = 20.0


def input_sequence(name: str, n_steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Known inputs u (n_steps, n_u) and process noise w (n_steps, n), both held over each step."""
    spec = get_plant(name)
    t = np.arange(n_steps) * DELTA[name]
    if name == "wac":
        u = np.zeros((n_steps, 0))
        w = rng.normal(size=(n_steps, 2)) * np.array([0.01, 0.1])
    else:
        u = np.stack([0.5 * np.sin(0.7 * t), np.where((t // 3.0) % 2 == 0, 0.3, -0.2), 0.05 * t - 0.5], axis=-1)
        w = rng.normal(size=(n_steps, spec.n)) * 0.02
    return u, w


def twin_reference(name: str, x0: np.ndarray, u: np.ndarray, w: np.ndarray, params=None) -> np.ndarray:
    """The twin integrated with solve_ivp (DOP853, rtol = atol = 1e-12) step by step with held inputs: (N+1, n)."""
    spec = get_plant(name)
    p = spec.default_params() if params is None else {**spec.default_params(), **params}
    xs = [np.asarray(x0, dtype=np.float64)]
    h = DELTA[name]
    for k in range(len(w)):
        uk = u[k] if u.shape[1] else None
        sol = solve_ivp(
            lambda t, x: spec.f(x, uk, w[k], p), (k * h, (k + 1) * h), xs[-1], method="DOP853", rtol=1e-12, atol=1e-12
        )
        assert sol.success
        xs.append(sol.y[:, -1])
    return np.array(xs)


def run_cs(unzipdir, name: str, x0: np.ndarray, u: np.ndarray, w: np.ndarray, start=None) -> np.ndarray:
    """Co-Simulation run of the FMU with the inputs held per step; states (N+1, n), t = k * Delta from integers."""
    spec = get_plant(name)
    h = DELTA[name]
    start = dict(start or {})
    start.update(dict(zip(spec.state_names, x0)))
    with open_fmu(unzipdir) as file, file.instantiate("cs") as fmu:
        fmu.initialize(0.0, start)
        states = file.refs(spec.state_names)
        held = file.refs(spec.noise_names + tuple(v.name for v in spec.inputs))
        xs = [fmu.get_reals(states)]
        for k in range(len(w)):
            fmu.set_reals(held, np.concatenate([w[k], u[k]]))
            fmu.do_step(k * h, h)
            xs.append(fmu.get_reals(states))
    return np.array(xs)


def initial_state(name: str, rng: np.random.Generator) -> np.ndarray:
    return np.array([1.0, 0.0]) if name == "wac" else rng.normal(size=6)


@pytest.mark.parametrize("name", PLANTS)
def test_cs_trajectory_matches_twin_solve_ivp(unzipped, name):
    rng = np.random.default_rng(20240601)
    n_steps = round(HORIZON / DELTA[name])
    u, w = input_sequence(name, n_steps, rng)
    x0 = initial_state(name, rng)
    ref = twin_reference(name, x0, u, w)
    assert np.ptp(ref, axis=0).min() > 0.05  # the trajectory really moves in every state
    # fine internal step: RK4 global error ~ (1e-3)^4
    fine = run_cs(unzipped[(name, 2)], name, x0, u, w, start={"max_step": 1e-3})
    assert np.max(np.abs(fine - ref)) < 1e-11  # measured: 2.6e-14 (wac), 5.6e-13 (three_inertia)
    # default max_step = 0.01 s: RK4 error still far below any noise level of the benchmarks
    default = run_cs(unzipped[(name, 2)], name, x0, u, w)
    err = np.max(np.abs(default - ref))
    assert err < 1e-7  # measured: 2.7e-10 (wac), 5.6e-9 (three_inertia)
    # a coarser max_step scales the error like (sub-step)^4: max_step really is the internal RK4 step
    h = DELTA[name]
    coarse = run_cs(unzipped[(name, 2)], name, x0, u, w, start={"max_step": 0.02})
    sub_default, sub_coarse = h / np.ceil(h / 0.01 - 1e-9), h / np.ceil(h / 0.02 - 1e-9)
    ratio = np.max(np.abs(coarse - ref)) / err
    assert 0.7 < ratio / (sub_coarse / sub_default) ** 4 < 1.4, ratio


@pytest.mark.parametrize("name", PLANTS)
def test_fmi2_and_fmi3_builds_agree(unzipped, name):
    rng = np.random.default_rng(7)
    n_steps = round(HORIZON / DELTA[name])
    u, w = input_sequence(name, n_steps, rng)
    x0 = initial_state(name, rng)
    a = run_cs(unzipped[(name, 2)], name, x0, u, w)
    b = run_cs(unzipped[(name, 3)], name, x0, u, w)
    np.testing.assert_array_equal(a, b)  # same equations, same compiler flags: bit-identical


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_me_derivatives_match_twin(unzipped, name, version):
    spec = get_plant(name)
    rng = np.random.default_rng(11)
    params = {p.name: p.default * rng.uniform(0.5, 1.5) for p in spec.params}
    u_names = [v.name for v in spec.inputs]
    with open_fmu(unzipped[(name, version)]) as file, file.instantiate("me") as fmu:
        fmu.initialize(0.0, params)
        der = file.refs([f"der({s})" for s in spec.state_names])
        channels = file.refs(spec.channel_names)
        held = file.refs(tuple(u_names) + spec.noise_names)
        for _ in range(50):
            x = rng.normal(scale=2.0, size=spec.n)
            u = rng.normal(size=len(u_names))
            w = rng.normal(scale=0.5, size=spec.n)
            dx = fmu.derivatives(x, np.concatenate([u, w]), inputs=held)
            expected = spec.f(x, u if u_names else None, w, params)
            np.testing.assert_allclose(dx, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(expected).max()))
            # the der(x) variables and the sensor outputs agree with the same state (the inputs keep their values)
            np.testing.assert_array_equal(fmu.outputs(x, der), dx)
            np.testing.assert_allclose(
                fmu.outputs(x, channels),
                spec.h(spec.channel_names, x, params),
                rtol=0,
                atol=1e-12 * max(1.0, np.abs(x).max() ** 2),
            )


@pytest.mark.parametrize("version", VERSIONS)
def test_state_save_restore_is_bit_identical(unzipped, version):
    name = "three_inertia"
    spec = get_plant(name)
    rng = np.random.default_rng(3)
    u, w = input_sequence(name, 40, rng)
    h = DELTA[name]
    x0 = rng.normal(size=6)

    def advance(fmu, k0, k1):
        out = []
        for k in range(k0, k1):
            fmu.set({**dict(zip(spec.noise_names, w[k])), **dict(zip(["u1", "u2", "u3"], u[k]))})
            fmu.do_step(k * h, h)
            out.append(fmu.get(spec.state_names + spec.channel_names))
        return np.array(out)

    with instance(unzipped[(name, version)], "cs") as fmu:
        fmu.initialize(0.0, dict(zip(spec.state_names, x0)))
        advance(fmu, 0, 10)
        saved_x = fmu.get(spec.state_names)
        state = fmu.get_state()
        first = advance(fmu, 10, 40)
        fmu.set_state(state)
        second = advance(fmu, 10, 40)
        np.testing.assert_array_equal(first, second)
        blob = fmu.serialize_state(state)
        fmu.free_state(state)
        with instance(unzipped[(name, version)], "cs", "other") as other:
            other.initialize()
            restored = other.deserialize_state(blob)
            other.set_state(restored)
            np.testing.assert_array_equal(other.get(spec.state_names), saved_x)
            third = advance(other, 10, 40)
            other.free_state(restored)
        np.testing.assert_array_equal(first, third)
        # a corrupted serialized state is refused with a clear message
        with instance(unzipped[(name, version)], "cs", "bad") as bad:
            bad.initialize()
            call = "fmi2DeSerializeFMUstate" if version == 2 else "fmi3DeserializeFMUState"
            with pytest.raises(
                FmiCallError,
                match=rf"instance 'bad': {call} returned status 3 \(error\): .*not made "
                rf"by this FMU",
            ):
                bad.deserialize_state(b"x" * len(blob))
            assert any("not made by this FMU" in m.text for m in bad.log)


@pytest.mark.parametrize("version", VERSIONS)
def test_fifty_instances_stay_independent(unzipped, version):
    name = "wac"
    spec = get_plant(name)
    h = DELTA[name]
    n_inst, n_steps = 50, 30
    a_values = np.linspace(0.5, 2.0, n_inst)
    rng = np.random.default_rng(5)
    w = rng.normal(size=(n_inst, n_steps, 2)) * np.array([0.01, 0.1])
    with open_fmu(unzipped[(name, version)]) as file:
        instances = [file.instantiate("cs", f"i{i}") for i in range(n_inst)]
        noise, states = file.refs(spec.noise_names), file.refs(spec.state_names)
        for i, fmu in enumerate(instances):
            fmu.initialize(0.0, {"a": a_values[i], "x1": 0.5 + 0.01 * i})
        together = np.empty((n_inst, n_steps, 2))
        for k in range(n_steps):  # round robin: every instance advances one step in turn
            for i, fmu in enumerate(instances):
                fmu.set_reals(noise, w[i, k])
                fmu.do_step(k * h, h)
                fmu.get_reals(states, out=together[i, k])
    assert len({together[i, -1, 0] for i in range(n_inst)}) == n_inst  # all trajectories differ
    for i in (0, 17, 49):  # the same instance run alone gives exactly the same numbers
        with instance(unzipped[(name, version)], "cs") as alone:
            alone.initialize(0.0, {"a": a_values[i], "x1": 0.5 + 0.01 * i})
            for k in range(n_steps):
                alone.set(dict(zip(spec.noise_names, w[i, k])))
                alone.do_step(k * h, h)
                np.testing.assert_array_equal(alone.get(spec.state_names), together[i, k])


@pytest.mark.parametrize("version", VERSIONS)
def test_communication_point_checked_with_tolerance(unzipped, version):
    h = 0.1
    accumulated = np.cumsum(np.r_[0.0, np.full(29, h)])
    assert np.any(accumulated != np.arange(30) * h)  # the two ways of computing t really differ (by ulps)
    with instance(unzipped[("wac", version)], "cs") as fmu:
        fmu.initialize()
        for k in range(30):  # the FMU accepts both: it compares with a tolerance
            fmu.do_step(k * h if k % 2 else float(accumulated[k]), h)
        with pytest.raises(
            FmiCallError,
            match=rf"fmi{version}DoStep returned status 3 \(error\) from t = 3.000001 "
            r"over 0.1 s: .*does not match the FMU time",
        ):
            fmu.do_step(30 * h + 1e-6, h)  # a skipped or shifted communication point is an error
        fmu.do_step(30 * h, h)  # still usable afterwards


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_calls_are_refused_with_a_message(unzipped, version):
    set_real = "fmi2SetReal" if version == 2 else "fmi3SetFloat64"
    with instance(unzipped[("three_inertia", version)], "cs") as fmu:
        with pytest.raises(FmiCallError, match=r"InitializationMode returned status 3 \(error\): .*J1 must be > 0"):
            fmu.initialize(0.0, {"J1": 0.0})
        assert any("J1 must be > 0" in m.text for m in fmu.log)
    with instance(unzipped[("three_inertia", version)], "cs") as fmu:
        fmu.initialize()
        with pytest.raises(FmiCallError, match=rf"{set_real} returned status 3 \(error\) setting \['th1'\]"):
            fmu.set({"th1": 1.0})  # a state start value after initialization
        with pytest.raises(FmiCallError, match=rf"{set_real} returned status 3"):
            fmu.set({"h_th12": 1.0})  # an output
        with pytest.raises(FmiCallError, match=rf"{set_real} returned status 3"):
            fmu.set({"J2": -1.0})  # tunable, but invalid: refused, old value kept
        assert fmu.get(["J2"])[0] == 2.0
        fmu.set({"J2": 3.0, "max_step": 0.005})  # tunable between steps
        fmu.do_step(0.0, 0.05)
        assert fmu.get(["J2", "max_step"]).tolist() == [3.0, 0.005]
    with instance(unzipped[("wac", version)], "cs") as fmu:
        fmu.initialize(0.0, {"x2": 1e300, "b": -1e3})  # an unstable pendulum started far out overflows
        with pytest.raises(FmiCallError, match="DoStep returned status 3 .*non-finite"):
            for k in range(20):
                fmu.do_step(k * 0.1, 0.1)
        with pytest.raises(PlantError, match="not found; valid Real/Float64 variables: time, x1, x2"):
            fmu.set({"x3": 1.0})
