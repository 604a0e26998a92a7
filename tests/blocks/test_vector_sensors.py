"""Sensors vectorized over nodes (``blocks.sensors``: linear rows, shared functions; ``blocks.estimators
.signatures``): the power-grid PMU channels declare their rows (angles, speeds) and one family (electrical
powers), so the nodes of a large network form a few signature groups, and every estimator gives the numbers
of the old per-node evaluation (each sensor a plain function of its own) to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest

from blocks_test_driver import measurements, simulate
from dcukf.blocks import cukf
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_group
from dcukf.blocks.models import TwinModel
from dcukf.blocks.ports import NodeConfig
from dcukf.blocks.sensors import SensorModel, SharedOutputs
from dcukf.plants.power_grid.twin import load_case, spec as grid_spec

KINDS = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("state_diffusion", {"fusion_weights": "ci"}),
    ("subspace", {}),
    ("info_diffusion", {"mean": "information"}),
    ("info_diffusion", {"mean": "diffusion"}),
    ("hinf", {"theta": 10.0}),
    ("wac_ukf", {"rounds": 2}),
    ("centralized", {}),
]


def pmu_outputs(v: int, m: int = 5) -> list[tuple[str, ...]]:
    """The sensors (each a tuple of channels) of PMU node v: speeds, angles, powers, pairs of powers of two
    machines, a speed stacked with a power (a mixed sensor) and a node with two sensors."""
    i = (v - 1) % m + 1
    j = i % m + 1
    kind = v % 6
    if kind == 0:
        return [(f"h_omega{i}",)]
    if kind == 1:
        return [(f"h_delta{i}_1",) if i > 1 else (f"h_omega{i}",)]
    if kind == 2:
        return [(f"h_pe{i}",)]
    if kind == 3:
        return [(f"h_pe{i}", f"h_pe{j}")]
    if kind == 4:
        return [(f"h_omega{i}", f"h_pe{i}")]
    return [(f"h_omega{j}",), (f"h_pe{i}",)]


def grid_network(N: int, plain: bool = False, dt: float = 0.02):
    """power_grid_14's twin (RK4, 2 sub-steps) and N PMU nodes on a ring (each node joined to the next two on
    either side). ``plain``: every sensor a plain function (the old per-node evaluation)."""
    spec = grid_spec("power_grid_14")
    n = spec.n
    Q = dt**2 * np.diag(np.tile([0.0, 0.5**2], n // 2)) + 1e-10 * np.eye(n)
    model = TwinModel.from_plant(spec, dt, Q, m=2, comminution="per_period")
    sensors, nodes = {}, []
    for v in range(1, N + 1):
        names = []
        for k, outs in enumerate(pmu_outputs(v)):
            name = f"pmu{v}_{k}"
            std = np.array([0.02 if o.startswith("h_omega") else 0.01 for o in outs])
            sm = SensorModel.from_plant(spec, outs, np.diag(std**2), name=name)
            sensors[name] = SensorModel(name, sm.h, sm.R, jac=sm.jac) if plain else sm
            names.append(name)
        nb = {v, (v % N) + 1, ((v + 1) % N) + 1, ((v - 2) % N) + 1, ((v - 3) % N) + 1}
        nodes.append(NodeConfig(v, tuple(sorted(nb)), {}, tuple(names)))
    return model, sensors, nodes


def _priors(nodes, x, P):
    ids = [c.node for c in nodes] + [0]
    return {l: x.copy() for l in ids}, {l: P.copy() for l in ids}


def _run(kind, opts, N, plain, ticks=8, B=2):
    model, sensors, nodes = grid_network(N, plain)
    case = load_case("ieee14")
    rng = np.random.default_rng(5)
    x_true0 = case.x0 + 0.05 * rng.standard_normal((B, model.n))
    truth = simulate(lambda x: model.propagate(x), x_true0, ticks, model.Q, rng)
    periods = {s: 1 + (i % 2) for i, s in enumerate(sensors)}  # half of the sensors every other tick
    samples = measurements(truth, sensors, periods, rng)
    x0, P0 = _priors(nodes, np.tile(case.x0, (B, 1)), np.tile(0.01 * np.eye(model.n), (B, 1, 1)))
    group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    K = group.neighbour_table()[0].shape[1]
    delivered = np.ones((K, B, len(group.nodes)), dtype=bool)
    xs, Ps = [], []
    for k in range(ticks):
        if k > 0:
            group.predict(k, None)
        group.update(k, samples(k))
        for r in range(group.rounds):
            group.exchange(k, r, delivered)
        x, P, div = group.estimate()
        assert not div.any()
        xs.append(np.array(x))
        Ps.append(np.array(P))
    return group, np.stack(xs), np.stack(Ps)


@pytest.mark.parametrize("kind,opts", KINDS)
def test_vectorized_sensors_give_the_numbers_of_the_per_node_evaluation(kind, opts):
    N = 1 if kind == "centralized" else 24
    _, x_new, P_new = _run(kind, opts, N, plain=False)
    _, x_old, P_old = _run(kind, opts, N, plain=True)
    np.testing.assert_allclose(x_new, x_old, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P_new, P_old, rtol=1e-12, atol=1e-12 * np.abs(P_old).max())


def test_pmu_channels_declare_rows_and_one_power_family():
    spec = grid_spec("power_grid_14")
    speed = SensorModel.from_plant(spec, "h_omega3", 1.0)
    angle = SensorModel.from_plant(spec, "h_delta4_1", 1.0)
    power = SensorModel.from_plant(spec, ("h_pe2", "h_pe5"), np.eye(2))
    mixed = SensorModel.from_plant(spec, ("h_delta2_1", "h_pe2"), np.eye(2))
    other = SensorModel.from_plant(spec, "h_pe1", 1.0)
    assert speed.is_linear and angle.is_linear and not power.is_linear
    np.testing.assert_array_equal(speed.C, np.eye(10)[[5]])
    np.testing.assert_array_equal(angle.C[0], np.eye(10)[6] - np.eye(10)[0])
    assert power.is_shared and power.columns == (1, 4) and power.rows is None
    assert mixed.columns == (-1, 1)
    np.testing.assert_array_equal(mixed.rows, [np.eye(10)[2] - np.eye(10)[0], np.zeros(10)])
    assert other.shared.key == power.shared.key  # one family: every node measuring a power
    X = load_case("ieee14").x0 + 0.3 * np.random.default_rng(0).standard_normal((3, 7, 10))
    for sm in (speed, angle, power, mixed, other):
        ref = spec.h(tuple(c.name for c in spec.channels if c.name in _names(sm)), X)  # channel by channel
        got = _declared_h(sm, X)
        np.testing.assert_array_equal(got, sm.h(X))
        assert got.shape == ref.shape


def test_stack_keeps_the_declarations():
    """sensors.stack of PMU sensors: linear ones stay linear (C stacked); linear and power sensors of the one
    family stay one shared sensor (columns and rows concatenated), equal to the stacked h; sensors of two
    different shared functions are a plain h."""
    from dcukf.blocks.sensors import stack

    spec = grid_spec("power_grid_14")
    speed = SensorModel.from_plant(spec, "h_omega3", 1.0)
    angle = SensorModel.from_plant(spec, "h_delta4_1", 2.0)
    power = SensorModel.from_plant(spec, ("h_pe2", "h_pe5"), np.eye(2))
    mixed = SensorModel.from_plant(spec, ("h_delta2_1", "h_pe2"), np.eye(2))
    X = load_case("ieee14").x0 + 0.3 * np.random.default_rng(1).standard_normal((3, 7, 10))
    lin = stack([speed, angle])
    assert lin.is_linear
    np.testing.assert_array_equal(lin.C, np.concatenate([speed.C, angle.C]))
    both = stack([speed, power, mixed, angle])
    assert both.is_shared and both.shared.key == power.shared.key
    assert both.columns == (-1, 1, 4, -1, 1, -1)
    np.testing.assert_array_equal(both.R, np.diag([1.0, 1, 1, 1, 1, 2]))
    np.testing.assert_array_equal(_declared_h(both, X), both.h(X))
    np.testing.assert_array_equal(both.h(X), np.concatenate([speed.h(X), power.h(X), mixed.h(X), angle.h(X)], -1))
    only_power = stack([power, SensorModel.from_plant(spec, "h_pe1", 1.0)])
    assert only_power.is_shared and only_power.rows is None and only_power.columns == (1, 4, 0)
    np.testing.assert_array_equal(_declared_h(only_power, X), only_power.h(X))
    foreign = SensorModel(
        "foreign",
        lambda x: x[..., :1] ** 2,
        1.0,
        shared=SharedOutputs("another function", lambda x: x[..., :1] ** 2, 1),
        columns=(0,),
    )
    plain = stack([power, foreign])
    assert not plain.is_shared and not plain.is_linear
    np.testing.assert_array_equal(plain.h(X), np.concatenate([power.h(X), X[..., :1] ** 2], -1))


def _names(sm):
    return sm.name.split("+")


def _declared_h(sm: SensorModel, X: np.ndarray) -> np.ndarray:
    """h from the declarations alone (C, or the shared columns and the linear rows)."""
    if sm.is_linear:
        return X @ sm.C.T
    F = sm.shared(X)
    out = F[..., [max(c, 0) for c in sm.columns]]
    if sm.rows is not None:
        out = np.where(np.array(sm.columns) >= 0, out, X @ sm.rows.T)
    return out


def test_a_large_pmu_network_is_a_few_signature_groups():
    """1,000 nodes: the old per-node sensors give one signature group (one CUKF update) per sampled node; the
    declared ones one per family pattern, whatever N."""
    counts = {}
    for N in (60, 1000):
        for plain in (False, True):
            model, sensors, nodes = grid_network(N, plain)
            case = load_case("ieee14")
            x0, P0 = _priors(nodes, case.x0[None], 0.01 * np.eye(10)[None])
            g = build_group("info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
            counts[N, plain] = len(g.sensing.signature_groups(np.ones(len(g.layout.names), dtype=bool)))
    assert counts[60, True] == 60 and counts[1000, True] == 1000
    assert counts[60, False] == counts[1000, False] <= 6


def _count_power_calls(monkeypatch) -> list:
    """From now on, the shape of every call of the swing equations' electrical power."""
    from dcukf.plants.power_grid import twin

    calls = []
    real = twin.SwingEquations.electrical_power

    def counting(self, x):
        calls.append(np.shape(x))
        return real(self, x)

    monkeypatch.setattr(twin.SwingEquations, "electrical_power", counting)
    return calls


def _pmu_group(kind: str, N: int, **options):
    model, sensors, nodes = grid_network(N)
    case = load_case("ieee14")
    x0, P0 = _priors(nodes, case.x0[None], 0.01 * np.eye(10)[None])
    return build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=options), sensors


def test_one_call_of_the_shared_function_per_signature_group(monkeypatch):
    """The electrical powers of every node measuring one are computed in one call per tick."""
    g, sensors = _pmu_group("isolated", 300)
    frame = {s: np.zeros((1, sm.p)) for s, sm in sensors.items() if sm.is_shared}  # every power sensor
    calls = _count_power_calls(monkeypatch)
    g.update(0, frame)
    groups = g.sensing.signature_groups(np.array([sensors[s].is_shared for s in g.layout.names]))
    assert len(calls) == len(groups) <= 4
    assert sum(c[1] for c in calls) == sum(len(gr.idx) for gr in groups)  # each call serves all its nodes


def test_hinf_evaluates_its_neighbours_power_sensors_in_one_call_per_output_dimension(monkeypatch):
    """hinf's information update evaluates every neighbour's sensor at each receiver: the electrical powers
    in one call per output dimension (1 and 2 here), not one per sensor."""
    g, sensors = _pmu_group("hinf", 300, theta=10.0)
    g.update(0, {s: np.zeros((1, sm.p)) for s, sm in sensors.items()})
    K = g.neighbour_table()[0].shape[1]
    calls = _count_power_calls(monkeypatch)
    g.exchange(0, 0, np.ones((K, 1, len(g.nodes)), dtype=bool))
    assert len(calls) == 2 and all(c == (1, 300, 10) for c in calls)


def test_a_plain_third_party_sensor_still_works_beside_declared_ones():
    """A sensor given only as a function (here one that reads x[..., k] through a Python loop over the leading
    points, not vectorized) is its own family, and the update equals cukf.update with that function."""
    model, sensors, nodes = grid_network(6)

    def slow(x):
        x = np.asarray(x)
        flat = x.reshape(-1, x.shape[-1])
        return np.array([[np.sin(r[0]) + r[3]] for r in flat]).reshape(x.shape[:-1] + (1,))

    sensors["third"] = SensorModel("third", slow, [[0.01]])
    nodes[0] = NodeConfig(nodes[0].node, nodes[0].neighbours, {}, nodes[0].sensors + ("third",))
    case = load_case("ieee14")
    x0, P0 = _priors(nodes, case.x0[None], 0.01 * np.eye(10)[None])
    g = build_group("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    y = np.array([[0.7]])
    g.update(0, {"third": y})
    from dcukf.blocks.linalg import Factor, cholesky

    P = 0.01 * np.eye(10)[None]
    ref = cukf.update(slow, np.array([[[0.01]]]), g.rule, case.x0[None], Factor(P, cholesky(P)[0]), y)
    x, Pn, _ = g.estimate()
    np.testing.assert_allclose(x[0, 0], ref.x[0], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(Pn[0, 0], ref.P[0], rtol=1e-13, atol=1e-17)


def test_shared_declarations_are_checked():
    f = SharedOutputs("f", lambda x: x[..., :3], 3)
    with pytest.raises(BlockError, match="columns must be 2 indices into the 3 outputs"):
        SensorModel("s", lambda x: x[..., :2], np.eye(2), shared=f, columns=(0, 3))
    with pytest.raises(BlockError, match="outputs with column -1 are linear and need rows"):
        SensorModel("s", lambda x: x[..., :2], np.eye(2), shared=f, columns=(0, -1))
    with pytest.raises(BlockError, match="either C"):
        SensorModel("s", lambda x: x[..., :1], [[1.0]], C=[[1.0, 0.0, 0.0]], shared=f, columns=(0,))
    with pytest.raises(BlockError, match="without the shared function"):
        SensorModel("s", lambda x: x[..., :1], [[1.0]], columns=(0,))
