"""The detectability figures of a scenario, without a campaign (what ``dcukf check`` prints, and the error maps
``dcukf reproduce`` reports):

* local and collective observability ranks of the nominal pair (the process model linearized at the default
  initial estimate, each node's sensors), and the collectively invisible directions;
* the windowed one-hop collective-detectability Gramian (eq. gramian) of the *nominal* pair over the
  scenario's sampling schedule: its projected eigenvalue floor per node (the realized Gramian, on a run's
  own F and J, is what ``dcukf reproduce`` reports);
* for every estimator whose kind states assumptions of its own (``FilterNode.assumption_report``, e.g.
  ``hinf``: the constants of Assumption 2 and its finite-prefix margin, checked on the first N ticks of run 0);
* on a time-varying graph (``network.topology`` / ``network.membership``): the projected Gramian floor per
  node over the union graph and over each distinct topology of a schedule (random switching: the union graph,
  the per-tick graphs vary);
* for a linear model: the spectral radius of every estimator's error map on the quotient (``error_map_radii``):
  the map over one hyperperiod of the sampling schedule at the end of the scenario's horizon, obtained by
  driving the estimator's own node blocks (see docs/benchmarks.md, "The error map on the quotient").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from dcukf import quotient
from dcukf.blocks.estimators import ESTIMATORS
from dcukf.blocks.estimators.assumptions import NominalBounds
from dcukf.blocks.ports import Delivery, NodeBlock
from dcukf.cosim.campaign import observability
from dcukf.cosim.campaign.arrays import range_basis
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.assembly import EstimatorSetup, RunSetup, assemble
from dcukf.cosim.run.resolve import load_scenario


@dataclass
class CheckReport:
    """Figures of ``check``; ``format()`` renders them for the terminal."""

    scenario: str
    nodes: list[int]
    local_ranks: dict[int, int]
    collective_rank: int
    n: int
    invisible: np.ndarray
    window: int
    floor: dict[int, float]
    floor_full: dict[int, float]
    at: np.ndarray
    assumptions: dict[str, tuple[str, str]] = field(default_factory=dict)  # estimator -> (kind, text)
    radii: list["ErrorMapRadius"] = field(default_factory=list)
    radii_note: str = ""
    topologies: list["TopologyFloor"] = field(default_factory=list)
    topology_note: str = ""
    floor_scale: dict[int, float] = field(default_factory=dict)  # largest projected eigenvalue over n >= N
    longer: "LongerWindows | None" = None  # the floors of longer windows where one is numerically zero

    def numerically_zero(self) -> list[int]:
        """Nodes whose projected floor is zero to working precision relative to the Gramian's scale
        (``floor_is_zero``): collective detectability is not shown over this window."""
        return [v for v in self.nodes if v in self.floor_scale and floor_is_zero(self.floor[v], self.floor_scale[v])]

    def to_dict(self) -> dict:
        """The figures as plain data (``dcukf check --json``; ``invisible`` as a list of directions, floats
        that do not exist left for ``strict_json`` to null)."""
        doc = asdict(self)
        doc["invisible"] = [list(col) for col in np.asarray(self.invisible).T] if self.invisible.size else []
        doc["assumptions"] = {name: {"kind": kind, "text": text} for name, (kind, text) in self.assumptions.items()}
        return doc

    def format(self) -> str:
        lines = [
            f"scenario {self.scenario}: n = {self.n}",
            f"observability ranks of the nominal pair, linearized at the default estimate "
            f"[{', '.join(f'{c:.4g}' for c in self.at)}] (rtol 1e-9 of the largest singular value):",
        ]
        lines += [f"  node {v}: local rank {self.local_ranks[v]} of {self.n}" for v in self.nodes]
        lines.append(f"  collective: rank {self.collective_rank} of {self.n}")
        if self.invisible.size:
            for col in self.invisible.T:
                lines.append(f"  invisible direction: [{', '.join(f'{c:.4g}' for c in col)}]")
        lines.append(f"nominal windowed collective-detectability Gramian, N = {self.window}, floor over n >= N:")
        zero = set(self.numerically_zero())
        for v in self.nodes:
            rel = (
                f", {self.floor[v] / self.floor_scale[v]:.2g} of the largest eigenvalue {self.floor_scale[v]:.3g}"
                if self.floor_scale.get(v, 0) > 0
                else ""
            )
            flag = "   NOT SHOWN over this window (numerically zero)" if v in zero else ""
            lines.append(
                f"  node {v}: projected floor {self.floor[v]:.4g}{rel}   (full space: {self.floor_full[v]:.3g}){flag}"
            )
        if zero:
            lines.append(
                f"  {len(zero)} of {len(self.nodes)} nodes: the floor is zero to working precision "
                f"(<= {ZERO_REL:g} of the Gramian's largest projected eigenvalue): collective "
                f"detectability is not shown over N = {self.window}."
            )
            if self.longer is not None:
                lines.extend("  " + t for t in self.longer.lines(sorted(zero)))
        if self.topologies:
            lines.append(f"time-varying graph: {self.topology_note}")
            lines.append(f"  collective detectability (projected Gramian floor, N = {self.window}) per topology:")
            for tp in self.topologies:
                worst = min(tp.floor.values()) if tp.floor else float("nan")
                blind = [v for v, f in tp.floor.items() if not f > DETECTABLE_TOL]
                verdict = (
                    f"every node collectively detectable (min floor {worst:.4g})"
                    if not blind
                    else f"NOT detectable at nodes {blind} (floor <= {DETECTABLE_TOL:g}; min {worst:.4g})"
                )
                lines.append(
                    f"  {tp.label}: {len(tp.edges)} edges, {tp.components} connected part"
                    f"{'s' if tp.components != 1 else ''}; {verdict}"
                )
                lines.append("    " + "  ".join(f"node {v}: {f:.4g}" for v, f in tp.floor.items()))
        for name, (kind, text) in self.assumptions.items():
            lines.append(f"{kind} '{name}': {text}")
        if self.radii:
            r0 = self.radii[0]
            lines.append(
                f"error map on the quotient (linear model, noise-free, every message delivered), over one "
                f"hyperperiod of {r0.steps} ticks after tick n:"
            )
            for r in self.radii:
                state = f"settled by tick n = {r.at_tick}" if r.settled else f"not settled at the cap n = {r.at_tick}"
                lines.append(
                    f"  {r.name:20s} per-tick spectral radius {r.per_tick:.6f} "
                    f"(over the hyperperiod {r.over_steps:.4g}; {state})"
                )
        elif self.radii_note:
            lines.append(f"error map on the quotient: {self.radii_note}")
        return "\n".join(lines)


#: a projected Gramian floor at or below this counts as "not collectively detectable" in the topology report
DETECTABLE_TOL = 1e-9
#: a projected floor at or below ZERO_REL times the Gramian's largest projected eigenvalue is zero to working
#: precision: eigvalsh resolves eigenvalues to about n eps |G| and the N congruences of the window add their
#: rounding, so a floor below 1e-12 of the scale is within rounding of zero. Measured: power_grid_npcc's floors
#: at N = 8 lie at -9e-17 .. 9e-15 of the scale (an unseen direction), three-inertia node 1 alone with
#: neighbour 3 at 6e-18; a weak but real floor (three-inertia nodes 1-2 as a pair, N = 8: 3.7e-9 of the
#: scale, 1.19 at N = 16) stays above it
ZERO_REL = 1e-12


def floor_is_zero(floor: float, scale: float, rel: float = ZERO_REL) -> bool:
    """True when the projected floor is zero to working precision relative to ``scale`` (the Gramian's largest
    projected eigenvalue over the same ticks): floor <= rel * scale (a negative floor always is)."""
    return not (floor > rel * abs(scale))


@dataclass(frozen=True)
class LongerWindows:
    """Projected floors and scales of the nominal Gramian at longer windows (``windows``, ticks), per node,
    up to ``bound`` ticks (the scenario's horizon); ``shown[v]`` the shortest window whose floor at node v is not
    numerically zero (None: none within the bound)."""

    windows: tuple[int, ...]
    floor: dict[int, tuple[float, ...]]
    scale: dict[int, tuple[float, ...]]
    bound: int
    delta: float

    def shown(self, v: int) -> int | None:
        for N, f, s in zip(self.windows, self.floor[v], self.scale[v]):
            if not floor_is_zero(f, s):
                return N
        return None

    def lines(self, nodes: list[int]) -> list[str]:
        out = []
        for v in nodes:
            N = self.shown(v)
            if N is None:
                out.append(
                    f"node {v}: not shown by any window up to {self.windows[-1] if self.windows else 0} ticks "
                    f"(the horizon bound is {self.bound} ticks)"
                )
            else:
                i = self.windows.index(N)
                out.append(
                    f"node {v}: shown over N = {N} ticks ({N * self.delta:g} s): floor {self.floor[v][i]:.4g}, "
                    f"{self.floor[v][i] / self.scale[v][i]:.2g} of the largest eigenvalue"
                )
        need = [self.shown(v) for v in nodes]
        got = [n for n in need if n is not None]
        if got and len(got) == len(need):
            out.append(f"suggested window: dcukf check --window {max(got)} (every node above shows it)")
        return out


def phase_gramians(F: np.ndarray, Jcol: np.ndarray, N: int) -> np.ndarray:
    """The windowed collective Gramian (eq. gramian, as ``observability.windowed_gramian``) of a constant F
    (n, n) and a periodic schedule, at each phase of the period: Jcol (L, c, n, n) the collective increments
    of one period (tick t at index t mod c); returns G (L, c, n, n), G[:, p] the Gramian over the N ticks
    ending at a tick t = p mod c: sum_{j<N} F^-jᵀ Jcol[(p - j) mod c] F^-j. Built by doubling
    (G_2N(p) = G_N(p) + F^-Nᵀ G_N(p - N) F^-N) from the window's binary digits: O(log N) congruences per phase."""
    n = F.shape[-1]
    Finv = np.linalg.solve(F, np.eye(n))
    # accumulate: G_acc over `done` ticks; block B_k of 2^k ticks with its map M_k = F^-(2^k)
    G_acc, done = np.zeros_like(Jcol), 0
    Bk, Mk, size = Jcol.copy(), Finv, 1
    while True:
        if N & size:
            # G over done + size ticks ending at p: the newest `done` ticks, then the block shifted back by done
            shift = np.roll(Bk, done, axis=1)  # Bk at phase p - done
            Md = np.linalg.matrix_power(Finv, done)
            G_acc = G_acc + np.swapaxes(Md, -1, -2) @ shift @ Md
            done += size
        if 2 * size > N:
            break
        Bk = Bk + np.swapaxes(Mk, -1, -2) @ np.roll(Bk, size, axis=1) @ Mk
        Mk = Mk @ Mk
        size *= 2
    return 0.5 * (G_acc + np.swapaxes(G_acc, -1, -2))


@dataclass(frozen=True)
class TopologyFloor:
    """The nominal collective-detectability figures of one graph of a time-varying network: ``label`` (e.g.
    'union graph', 'topology 2 (from tick 40)'), ``edges``, ``components`` (connected parts), ``floor`` the
    projected Gramian floor per node over the nodes' one-hop neighbourhoods in this graph."""

    label: str
    edges: tuple[tuple[int, int], ...]
    components: int
    floor: dict[int, float]


def _floors(nodes: list[int], graph, Jt: np.ndarray, F: np.ndarray, window: int, Pi: np.ndarray, n: int) -> np.ndarray:
    """(L,) projected floor of the windowed one-hop collective Gramian over ``graph`` (Jt (T, L, n, n))."""
    nbr = [[graph.index(j) for j in graph.neighbours(v)] for v in nodes]
    Jcol = np.moveaxis(observability.collective_information(Jt, nbr), 1, 0)  # (L, T, n, n)
    Ft = np.broadcast_to(F, (len(nodes), Jt.shape[0], n, n))
    G = observability.windowed_gramian(Ft, Jcol, window)
    return observability.gramian_floor(G, Pi, window)


def topology_floors(
    scenario, Jt: np.ndarray, F: np.ndarray, window: int, Pi: np.ndarray
) -> tuple[list[TopologyFloor], str]:
    """Per graph of a time-varying network (the union graph, then each distinct topology of a schedule), the
    projected Gramian floors; and a one-line description of how the graph varies. Empty for a static graph."""
    from dcukf.cosim.core.graph import Graph
    from dcukf.cosim.run.wiring import topology_for

    net = scenario.network
    if not net.switching:
        return [], ""
    topo = topology_for(scenario)
    nodes = list(net.graph.nodes)
    spec = net.topology
    if spec.model == "schedule":
        sets = topo.distinct_topologies()
        union = tuple(sorted({e for _, es in sets for e in es}))
        note = f"schedule of {len(spec.schedule)} entries, {len(sets)} distinct topologies"
    else:
        sets = []
        union = net.graph.edges
        if spec.model == "bernoulli":
            note = (
                f"bernoulli switching, each edge up with p = {spec.p:g} per tick: the per-tick graphs vary, "
                f"reported over the union graph"
            )
        elif spec.model == "markov":
            note = (
                f"markov switching (p_fail = {spec.p_fail:g}, p_repair = {spec.p_repair:g} per tick): the "
                f"per-tick graphs vary, reported over the union graph"
            )
        else:
            note = "static edges"
    if net.membership:
        parts = []
        for m in net.membership:
            when = [
                f"joins at {m.join} s" if m.join is not None else "",
                f"leaves at {m.leave} s" if m.leave is not None else "",
            ]
            parts.append(f"node {m.node} " + " and ".join(w for w in when if w))
        note += "; membership: " + ", ".join(parts) + " (figures with every node present)"
    out = []
    graphs = [("union graph", union)] + [(f"topology {i + 1} (from tick {t})", es) for i, (t, es) in enumerate(sets)]
    for label, edges in graphs:
        g = Graph(tuple(nodes), tuple(edges))
        floor = _floors(nodes, g, Jt, F, window, Pi, scenario.n)
        out.append(TopologyFloor(label, tuple(edges), len(g.components()), dict(zip(nodes, map(float, floor)))))
    return out, note


def _nominal(setup: RunSetup) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray], dict[str, np.ndarray]]:
    """(A for ranks, F one period, C per node (stacked sensor Jacobians), J = H^T R^-1 H per sensor) at the
    default estimate."""
    sc = setup.scenario
    x = sc.estimates[0].mean
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below, by its matrix
        F = np.asarray(setup.model.linearize(x), dtype=np.float64)
        H = {s.name: np.atleast_2d(setup.sensor_models[s.name].jacobian(x)) for s in sc.sensors}
    if not np.isfinite(F).all():
        raise ValueError(
            "the process model linearized at the default estimate over one base period has non-finite "
            "entries (an overflow: check plant.parameters, model.parameters and base_period)"
        )
    for name, h in H.items():
        if not np.isfinite(h).all():
            raise ValueError(f"the Jacobian of sensor '{name}' at the default estimate has non-finite entries")
    A = getattr(setup.model, "A_c", None)
    A = F if A is None else np.asarray(A)
    J = {name: h.T @ np.linalg.solve(setup.sensor_models[name].R, h) for name, h in H.items()}
    C = {v: np.vstack([H[s.name] for s in sc.sensors_of(v)] or [np.zeros((0, sc.n))]) for v in sc.nodes}
    return A, F, C, J


def check_scenario(source: str, window: int = 8, error_map: bool = True) -> CheckReport:
    """Compute the detectability figures of scenario ``source`` (name or path); ``error_map``: also the
    quotient spectral radius of every estimator's error map when the model is linear."""
    sc = load_scenario(source)
    check_cost(sc, len(sc.nodes), math.lcm(*[s.every for s in sc.sensors]) if sc.sensors else 1, window)
    setup = assemble(sc)
    try:
        return _figures(sc, setup, window, error_map)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # a scenario whose figures do not exist
        raise CosimError(
            f"{sc.path or sc.name}: the detectability figures of dcukf check do not exist: {exc}"
        ) from None
    finally:
        setup.close()


def _figures(sc, setup: RunSetup, window: int, error_map: bool) -> CheckReport:
    """The figures of ``check_scenario`` (``sc`` assembled as ``setup``)."""
    A, F, C, J = _nominal(setup)
    nodes = list(sc.nodes)
    ranks, coll = observability.local_and_collective_ranks(A, [C[v] for v in nodes], rtol=1e-9)
    null = observability.nullspace(A, np.vstack([C[v] for v in nodes]), rtol=1e-9)
    V = sc.metrics.invisible
    Pi = quotient.projector(V if V is not None else (null if null.size else None), n=sc.n)
    # J^col over a horizon of the window plus two full sampling cycles
    cycle = math.lcm(*[s.every for s in sc.sensors]) if sc.sensors else 1
    T = window + 2 * cycle + window
    Jt = np.zeros((T, len(nodes), sc.n, sc.n))
    for i, v in enumerate(nodes):
        for s in sc.sensors_of(v):
            for n in range(T):
                if s.samples_at(n):
                    Jt[n, i] += J[s.name]
    graph = sc.network.graph
    nbr = [[graph.index(j) for j in graph.neighbours(v)] for v in nodes]
    Jcol = np.moveaxis(observability.collective_information(Jt, nbr), 1, 0)  # (L, T, n, n)
    Ft = np.broadcast_to(F, (len(nodes), T, sc.n, sc.n))
    G = observability.windowed_gramian(Ft, Jcol, window)
    floor = observability.gramian_floor(G, Pi, window)
    floor_full = observability.gramian_floor(G, np.eye(sc.n), window)
    report = CheckReport(
        sc.name,
        nodes,
        dict(zip(nodes, ranks)),
        coll,
        sc.n,
        null,
        window,
        dict(zip(nodes, map(float, floor))),
        dict(zip(nodes, map(float, floor_full))),
        sc.estimates[0].mean,
    )
    report.floor_scale = dict(zip(nodes, map(float, _scale(G[:, window:], Pi))))
    if report.numerically_zero():
        report.longer = longer_windows(sc, J, F, Pi, window, bound=sc.grid.ticks - 1)
    report.topologies, report.topology_note = topology_floors(sc, Jt, F, window, Pi)
    for e in sc.estimators:  # the assumptions of each estimator kind's own (hinf: Assumption 2)
        bounds = nominal_bounds(setup, F, C, float(min(floor_full)), window, e.name)
        text = ESTIMATORS.get(e.kind).cls.assumption_report(bounds, dict(e.options))
        if text is not None:
            report.assumptions[e.name] = (e.kind, text)
    if error_map:
        if sc.model.kind == "linear":
            at = min(sc.grid.ticks - 1, MAX_MAP_TICKS)
            report.radii = error_map_radii(setup, at_tick=at)
            if at < sc.grid.ticks - 1:
                report.radii_note = (
                    f"the error map is followed up to tick {at:,} at most (the run has "
                    f"{sc.grid.ticks:,} ticks), to keep dcukf check bounded in time"
                )
        else:
            report.radii_note = (
                f"not computed: the model is '{sc.model.kind}', not linear (the map of a "
                "nonlinear filter depends on the estimates)"
            )
    return report


#: operations (L T N n^3: the windowed Gramian's matrix products) dcukf check spends at most, a few seconds
CHECK_BUDGET = 2e9
#: the last tick at which the error map of a linear model is computed at most (its ticks are run in Python)
MAX_MAP_TICKS = 20_000


def check_cost(sc, nodes: int, cycle: int, window: int) -> None:
    """CosimError when the Gramian window N over ``2 N + 2 cycle`` ticks costs more than ``CHECK_BUDGET``
    operations, naming the largest window that fits (``dcukf check`` stays bounded in time)."""

    def cost(w: int) -> float:
        return float(nodes) * (2 * w + 2 * cycle) * w * float(sc.n) ** 3

    if cost(window) <= CHECK_BUDGET:
        return
    w = window
    while w > 1 and cost(w) > CHECK_BUDGET:
        w = max(1, w // 2)
    raise CosimError(
        f"--window {window}: the Gramian of scenario '{sc.name}' over {2 * window + 2 * cycle:,} ticks "
        f"on {nodes} nodes (n = {sc.n}) needs about {cost(window):.2g} operations, too many for dcukf "
        f"check (at most {CHECK_BUDGET:.0g}, a few seconds); use --window {w} or less"
    )


def _scale(G: np.ndarray, Pi: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of UᵀGU (U a basis of range Π) over the ticks of G (L, T, n, n) -> (L,)."""
    U = range_basis(Pi)
    M = U.T @ G @ U
    return np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, -1, -2)))[..., -1].max(axis=-1)


def longer_windows(
    sc, J: dict[str, np.ndarray], F: np.ndarray, Pi: np.ndarray, window: int, bound: int
) -> LongerWindows:
    """Projected floors and scales of the nominal Gramian (``phase_gramians``) at windows 2, 4, 8, ... times
    ``window``, up to ``bound`` ticks, per node; stops once every node's floor is not numerically zero."""
    nodes = list(sc.nodes)
    c = math.lcm(*[s.every for s in sc.sensors]) if sc.sensors else 1
    t0 = c * math.ceil(max((s.offset for s in sc.sensors), default=0) / c)  # periodic from here on
    Jt = np.zeros((c, len(nodes), sc.n, sc.n))
    for i, v in enumerate(nodes):
        for s in sc.sensors_of(v):
            for k in range(c):
                if s.samples_at(t0 + k):
                    Jt[k, i] += J[s.name]
    graph = sc.network.graph
    Jcol = np.moveaxis(
        observability.collective_information(Jt, [[graph.index(j) for j in graph.neighbours(v)] for v in nodes]), 1, 0
    )  # (L, c, n, n)
    U = range_basis(Pi)
    wins, floors, scales = [], [], []
    N = 2 * window
    while N <= bound:
        M = U.T @ phase_gramians(F, Jcol, N) @ U
        lam = np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, -1, -2)))  # (L, c, r)
        wins.append(N)
        floors.append(lam[..., 0].min(axis=1))
        scales.append(lam[..., -1].max(axis=1))
        if not any(floor_is_zero(f, s) for f, s in zip(floors[-1], scales[-1])):
            break
        N *= 2
    fl = np.array(floors).reshape(len(wins), len(nodes))
    sl = np.array(scales).reshape(len(wins), len(nodes))
    return LongerWindows(
        tuple(wins),
        {v: tuple(map(float, fl[:, i])) for i, v in enumerate(nodes)},
        {v: tuple(map(float, sl[:, i])) for i, v in enumerate(nodes)},
        bound,
        float(sc.delta),
    )


def nominal_bounds(
    setup: RunSetup, F: np.ndarray, C: dict[int, np.ndarray], beta: float, window: int, name: str
) -> NominalBounds:
    """The bounds of Assumption 1 on the nominal pair for estimator ``name`` (``blocks.estimators.assumptions``);
    its prefix runs the estimator alone over the first ``window`` ticks of run 0 when asked."""
    from dcukf.cosim.run.master import run_batch

    sc = setup.scenario
    q = np.linalg.eigvalsh(setup.model.Q)

    def prefix(key: str) -> dict[int, np.ndarray]:
        short = sc.with_overrides(runs=1, estimators=[name], duration=str(window * sc.delta), log="none")
        sub = assemble(short)
        try:
            res = run_batch(sub, [0], log_level="none", keep=(key,))
        finally:
            sub.close()
        return {v: res.estimates[name][key][:, :window, i].swapaxes(0, 1) for i, v in enumerate(res.nodes[name])}

    return NominalBounds(
        P0_inv_max=max(float(np.linalg.eigvalsh(np.linalg.inv(g.cov))[-1]) for g in sc.estimates.values()),
        q_low=float(q[0]),
        q_high=float(q[-1]),
        f_check=float(np.linalg.norm(np.linalg.inv(F), 2)),
        h_bar=max((float(np.linalg.norm(c, 2)) for c in C.values() if c.size), default=0.0),
        r_low=min(float(np.linalg.eigvalsh(m.R)[0]) for m in setup.sensor_models.values()),
        d_bar=max(len(sc.network.graph.neighbours(v)) for v in sc.nodes),
        window=window,
        beta=beta,
        prefix=prefix,
    )


# --------------------------------------------------------------------------------- error map on the quotient
@dataclass(frozen=True)
class ErrorMapRadius:
    """Spectral radius of estimator ``name``'s error map on the quotient over the ``steps`` ticks after tick
    ``at_tick`` (one hyperperiod): ``per_tick`` = ``over_steps`` ** (1 / steps); ``invariant_dim`` the
    dimension of the unseen invariant part left out (``observability.quotient_spectral_radius``); ``settled``:
    the radius changed by less than ``RADIUS_TOL`` between the last two checkpoints (else ``at_tick`` is the
    cap and the value still drifts, e.g. covariance-intersection weights follow the growing variance along the
    invisible direction)."""

    name: str
    kind: str
    at_tick: int
    steps: int
    per_tick: float
    over_steps: float
    invariant_dim: int
    settled: bool
    history: tuple[tuple[int, float], ...] = ()  # (checkpoint tick, per-tick radius) in order


#: checkpoints of ``error_map_radii``: every CHECK_EVERY hyperperiods; settled when the per-tick radius moved
#: by less than RADIUS_TOL between two consecutive checkpoints
CHECK_EVERY = 10
RADIUS_TOL = 1e-6


def hyperperiod(setup: RunSetup) -> int:
    """Ticks after which the sampling schedule repeats: the lcm of the sensors' periods in ticks."""
    sc = setup.scenario
    return math.lcm(*[s.every for s in sc.sensors]) if sc.sensors else 1


def _exchange_all(blocks: list[NodeBlock], tick: int, batch: int) -> None:
    """Every exchange round of one tick with every message delivered (the master's protocol, ideal links)."""
    yes = np.ones(batch, dtype=bool)
    for r in range(max((b.rounds for b in blocks), default=0)):
        out = {}
        for b in blocks:
            if r < b.rounds:
                msg = b.outbox(tick, r)
                if msg is not None:
                    out[b.node] = msg
        for b in blocks:
            if r < b.rounds:
                b.receive(tick, r, [Delivery(out[j], yes) for j in b.neighbours if j in out])


def _step(
    blocks: list[NodeBlock], setup: RunSetup, tick: int, local: int, x_true: np.ndarray, u: np.ndarray | None
) -> None:
    """One tick of ``blocks`` (block tick ``local``) on noise-free measurements of ``x_true`` (B, n) sampled by
    the scenario's schedule at absolute tick ``tick``."""
    samples = {s.name: setup.sensor_models[s.name].h(x_true) for s in setup.sensors if s.samples_at(tick)}
    for b in blocks:
        if local > 0:
            b.predict(local, u)
        b.update(local, {s: samples[s] for s in b.sensors if s in samples})
    _exchange_all(blocks, local, x_true.shape[0])


def _probe(
    setup: RunSetup,
    spec,
    factory: EstimatorSetup,
    blocks: list[NodeBlock],
    truth: np.ndarray,
    at_tick: int,
    h: int,
    Pi: np.ndarray,
) -> observability.QuotientRadius:
    """The error map over the h ticks after ``at_tick`` of an estimator whose noise-free run ``blocks`` stands at
    ``at_tick`` with truth ``truth`` (1, n): L n probe runs from the truth plus each unit vector of the stacked
    node errors, with the blocks' covariances there."""
    sc, model, n = setup.scenario, setup.model, setup.scenario.n
    L = len(blocks)
    D = L * n
    probe = np.eye(D).reshape(D, L, n)
    xs = {b.node: truth + probe[:, i] for i, b in enumerate(blocks)}
    Ps = {b.node: np.broadcast_to(b.estimate().P[0], (D, n, n)).copy() for b in blocks}
    if L == 1:  # a single fusion centre (node 0): the factory reads the key 0
        xs, Ps = {0: xs[blocks[0].node]}, {0: Ps[blocks[0].node]}
        xs.update({v: xs[0] for v in sc.nodes})
        Ps.update({v: Ps[0] for v in sc.nodes})
    probes = factory.build_blocks(D, x0=xs, P0=Ps)
    x_true = np.broadcast_to(truth, (D, n)).copy()
    uD = setup.known_inputs(D)
    for k in range(1, h + 1):
        x_true = model.propagate(x_true, uD)
        _step(probes, setup, at_tick + k, k, x_true, uD)
    if any(b.estimate().diverged.any() for b in probes):
        raise CosimError(f"error map of '{spec.name}': a probe run reported a covariance failure")
    err = np.stack([b.estimate().x - x_true for b in probes], axis=1)  # (D probes, L, n)
    return observability.quotient_spectral_radius(err.reshape(D, D).T, Pi, L, steps=h)  # column b: probe b


def error_map_radii(setup: RunSetup, at_tick: int, estimators: list[str] | None = None) -> list[ErrorMapRadius]:
    """Per estimator, the per-tick spectral radius on the quotient of its error map over one hyperperiod, for
    a linear model (CosimError otherwise): at the first checkpoint where it has settled, at most at tick
    ``at_tick`` (the cap).

    On a linear model every estimator is affine in its estimates and measurements, and its covariances (hence
    gains and fusion weights) do not depend on the data. So: (1) the estimator runs one noise-free run from the
    scenario's prior (truth = the default estimate, propagated by the filter's own model and measured without
    noise), which gives each node's covariance at every tick; (2) at a checkpoint n its blocks are rebuilt
    with those covariances for L n probe runs, run b starting from the truth plus the b-th unit vector of the
    stacked node errors, and advanced one hyperperiod h on noise-free measurements with every message
    delivered: the final errors are exactly the columns of the error map Φ (L n, L n) over ticks n+1..n+h.
    Its quotient spectral radius (``observability.quotient_spectral_radius``) is reported per tick, ρ^(1/h).
    Checkpoints: every ``CHECK_EVERY`` hyperperiods and the cap.
    """
    sc = setup.scenario
    if sc.model.kind != "linear":
        raise CosimError(
            f"error map: scenario '{sc.name}' has a '{sc.model.kind}' model; the error map is a "
            "fixed matrix only for a linear model"
        )
    if at_tick < 0:
        raise CosimError(f"error map: at_tick must be >= 0, got {at_tick}")
    h = hyperperiod(setup)
    Pi = quotient.projector(sc.metrics.invisible, n=sc.n)
    model = setup.model
    out = []
    for spec in sc.estimators:
        if estimators is not None and spec.name not in estimators:
            continue
        factory = next(e for e in setup.estimators if e.name == spec.name)  # the master's factory
        blocks = factory.build_blocks(1)
        truth = np.asarray(sc.estimates[0].mean, dtype=np.float64)[None, :]
        u1 = setup.known_inputs(1)
        checks = sorted({*range(CHECK_EVERY * h, at_tick, CHECK_EVERY * h), at_tick})
        last, got, hist = None, None, []
        for tick in range(at_tick + 1):
            if tick > 0:
                truth = model.propagate(truth, u1)
            _step(blocks, setup, tick, tick, truth, u1)
            if tick == checks[0]:
                checks.pop(0)
                q = _probe(setup, spec, factory, blocks, truth, tick, h, Pi)
                settled = last is not None and abs(q.per_tick - last) < RADIUS_TOL
                hist.append((tick, q.per_tick))
                got = ErrorMapRadius(
                    spec.name, spec.kind, tick, h, q.per_tick, q.over_steps, q.invariant_dim, settled, tuple(hist)
                )
                if settled:
                    break
                last = q.per_tick
        out.append(got)
    return out
