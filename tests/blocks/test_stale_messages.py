"""Stale messages (delayed links) in the node groups: the 'propagate' policy of info_diffusion against a
hand-derived delayed-information filter on a linear two-node network (delays 1 and 2), 'naive' against its own
hand formula, the horizon, ages all zero equal to no ages at all, and every exchanging kind running with
delays."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_group
from dcukf.blocks.models import LinearModel
from dcukf.blocks.ports import NodeConfig
from dcukf.blocks.sensors import SensorModel

A = np.array([[1.0, 0.1], [-0.05, 0.98]])
Q = np.array([[2e-3, 1e-4], [1e-4, 5e-3]])
C = {"a": np.array([[1.0, 0.0]]), "b": np.array([[0.3, 1.0]])}
R = {"a": np.array([[0.04]]), "b": np.array([[0.09]])}
DELAY = {(2, 1): 1, (1, 2): 2}  # (sender, receiver) -> ticks
B, T = 3, 12


def network():
    model = LinearModel(A, Q, 0.1)
    sensors = {k: SensorModel.linear(k, C[k], R[k]) for k in C}
    nodes = [NodeConfig(1, (1, 2), {1: 0.5, 2: 0.5}, ("a",)), NodeConfig(2, (2, 1), {2: 0.5, 1: 0.5}, ("b",))]
    rng = np.random.default_rng(5)
    x = rng.standard_normal((B, 2))
    ys = []
    for n in range(T):
        if n:
            x = x @ A.T + rng.multivariate_normal(np.zeros(2), Q, B)
        ys.append({k: x @ C[k].T + rng.standard_normal((B, 1)) * np.sqrt(R[k][0, 0]) for k in C})
    x0 = {l: np.tile([0.5, -0.5], (B, 1)) for l in (0, 1, 2)}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in (0, 1, 2)}
    return model, sensors, nodes, x0, P0, ys


def ages_at(n: int, delays=DELAY) -> np.ndarray:
    """(K, B, L) ages of the two-node neighbour table (slot 0 own, slot 1 the other node) at tick n."""
    a = np.zeros((2, B, 2), dtype=np.int64)
    for l, (me, other) in enumerate(((1, 2), (2, 1))):
        d = delays[(other, me)]
        a[1, :, l] = d if n >= d else -1
    return a


def drive(group, ys, ages=ages_at, ticks=T):
    xs, Ps = [], []
    for n in range(ticks):
        if n:
            group.predict(n, None)
        group.update(n, ys[n])
        a = None if ages is None else ages(n)
        d = np.ones((2, B, 2), dtype=bool) if a is None else a >= 0
        for r in range(group.rounds):
            group.exchange(n, r, d, a)
        x, P, _ = group.estimate()
        xs.append(x.copy())
        Ps.append(P.copy())
    return np.stack(xs), np.stack(Ps)


def hand_filter(ys, policy: str, horizon: int = 5, fusion: str = "information"):
    """The delayed-information filter written out: per node a Kalman filter (x, P); at tick n node l fuses its
    own (psi_l, Omega_l) with node j's message of tick n - d_jl, moved forward d_jl steps (propagate: x <- A x,
    P <- A P A^T + Q, Omega = P^-1) or as received (naive), with weights 1/2, 1/2 (own alone when nothing
    arrived): Omega = sum_k w_k Omega_k, x = Omega^-1 sum_k w_k Omega_k psi_k. ``fusion = "state"``: state
    diffusion, x = sum_k w_k psi_k (psi moved by A^d), P the node's own. Plain loops, one run at a time."""
    out_x = np.zeros((T, B, 2, 2))
    out_P = np.zeros((T, B, 2, 2, 2))
    names = {1: "a", 2: "b"}
    for b in range(B):
        x = {l: np.array([0.5, -0.5]) for l in (1, 2)}
        P = {l: np.eye(2) for l in (1, 2)}
        sent: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        for n in range(T):
            for l in (1, 2):
                if n:
                    x[l] = A @ x[l]
                    P[l] = A @ P[l] @ A.T + Q
                Cm, Rm = C[names[l]], R[names[l]]
                S = Cm @ P[l] @ Cm.T + Rm
                K = P[l] @ Cm.T @ np.linalg.inv(S)
                x[l] = x[l] + K @ (ys[n][names[l]][b] - Cm @ x[l])
                P[l] = P[l] - K @ S @ K.T
                sent[(l, n)] = (x[l].copy(), P[l].copy())
            new = {}
            for l, j in ((1, 2), (2, 1)):
                d = DELAY[(j, l)]
                parts = [(1.0, x[l], np.linalg.inv(P[l]))]
                if n >= d and d <= horizon:
                    psi, Pj = sent[(j, n - d)]
                    if policy == "propagate":
                        for _ in range(d):
                            psi, Pj = A @ psi, A @ Pj @ A.T + Q
                    parts = [(0.5, x[l], np.linalg.inv(P[l])), (0.5, psi, np.linalg.inv(Pj))]
                if fusion == "state":
                    new[l] = (sum(w * p for w, p, _ in parts), P[l])
                    continue
                Om = sum(w * O for w, _, O in parts)
                q = sum(w * O @ p for w, p, O in parts)
                Pn = np.linalg.inv(Om)
                new[l] = (Pn @ q, Pn)
            for l in (1, 2):
                x[l], P[l] = new[l]
                out_x[n, b, l - 1], out_P[n, b, l - 1] = x[l], P[l]
    return out_x, out_P


def group(stale: str, horizon: int = 5, kind: str = "info_diffusion", **options):
    model, sensors, nodes, x0, P0, ys = network()
    opts = {"mean": "information"} if kind == "info_diffusion" else {}
    opts.update(options)
    if kind != "isolated":
        opts.update(stale=stale, horizon=horizon)
    return build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts), ys


@pytest.mark.parametrize("policy", ["propagate", "naive"])
def test_info_diffusion_equals_the_hand_derived_delayed_information_filter(policy):
    g, ys = group(policy)
    x, P = drive(g, ys)
    hx, hP = hand_filter(ys, policy)
    np.testing.assert_allclose(x, hx, rtol=0, atol=1e-10)
    np.testing.assert_allclose(P, hP, rtol=0, atol=1e-10)


def test_naive_and_propagate_differ_and_both_differ_from_no_delay():
    gp, ys = group("propagate")
    gn, _ = group("naive")
    g0, _ = group("propagate")
    xp, _ = drive(gp, ys)
    xn, _ = drive(gn, ys)
    x0, _ = drive(g0, ys, ages=None)
    assert np.abs(xp - xn)[3:].max() > 1e-3
    assert np.abs(xp - x0)[3:].max() > 1e-3
    # before any message has arrived (tick 0) every variant is the same local filter
    np.testing.assert_array_equal(xp[0], xn[0])


def test_ages_all_zero_give_exactly_the_undelayed_numbers(monkeypatch):
    """Exactly with the numpy groups; with the compiled kernels (which fuse the rounds of a delayed link
    model through the numpy code, blocks.estimators.compiled) to rounding."""
    for kernel, rtol in (("numpy", 0.0), ("auto", 1e-10)):
        monkeypatch.setenv("DCUKF_KERNEL", kernel)
        for kind in ("info_diffusion", "state_diffusion", "wac_ukf", "hinf"):
            extra = {"theta": 30.0} if kind == "hinf" else {}
            ga, ys = group("propagate", kind=kind, **extra)
            gb, _ = group("propagate", kind=kind, **extra)
            xa, Pa = drive(ga, ys, ages=lambda n: np.zeros((2, B, 2), dtype=np.int64))
            xb, Pb = drive(gb, ys, ages=None)
            np.testing.assert_allclose(xa, xb, rtol=rtol, atol=0, err_msg=f"{kernel} {kind}")
            np.testing.assert_allclose(Pa, Pb, rtol=rtol, atol=0, err_msg=f"{kernel} {kind}")


def test_horizon_drops_older_messages():
    """Horizon 1: node 2's messages from node 1 (delay 2) are dropped, so node 2 runs its own Kalman filter;
    node 1 still fuses node 2's (delay 1) messages."""
    g, ys = group("propagate", horizon=1)
    x, P = drive(g, ys)
    hx, hP = hand_filter(ys, "propagate", horizon=1)
    np.testing.assert_allclose(x, hx, rtol=0, atol=1e-10)
    local, _ = group("propagate", kind="isolated")
    lx, lP = drive(local, ys, ages=None)
    np.testing.assert_allclose(x[:, :, 1], lx[:, :, 1], rtol=0, atol=1e-12)
    assert np.abs(x[:, :, 0] - lx[:, :, 0]).max() > 1e-3


@pytest.mark.parametrize("policy", ["propagate", "naive"])
def test_state_diffusion_equals_its_hand_formula(policy):
    """state_diffusion's message is psi alone: 'propagate' moves it by A^d (the linear filter's mean)."""
    g, ys = group(policy, kind="state_diffusion")
    x, P = drive(g, ys)
    hx, hP = hand_filter(ys, policy, fusion="state")
    np.testing.assert_allclose(x, hx, rtol=0, atol=1e-10)
    np.testing.assert_allclose(P, hP, rtol=0, atol=1e-10)


@pytest.mark.parametrize("kind,opts", [("subspace", {}), ("wac_ukf", {"rounds": 3}), ("hinf", {"theta": 30.0})])
def test_every_exchanging_kind_runs_with_delays(kind, opts):
    gp, ys = group("propagate", kind=kind, **opts)
    gn, _ = group("naive", kind=kind, **opts)
    xp, Pp = drive(gp, ys)
    xn, Pn = drive(gn, ys)
    assert np.isfinite(xp).all() and np.isfinite(Pp).all() and np.isfinite(xn).all()
    assert not gp.diverged.any() and not gn.diverged.any()
    assert np.abs(xp - xn)[3:].max() > 1e-6


def test_bad_stale_options_are_clear_errors():
    with pytest.raises(BlockError, match=r"option 'stale'.*'sometimes' is not valid.*propagate, naive"):
        group("sometimes")
    with pytest.raises(BlockError, match=r"option 'horizon'.*must be >= 0, got -1"):
        group("naive", horizon=-1)


def test_run_chunks_give_the_same_numbers_with_delays():
    """A group split over its runs (RunChunks) handles stale messages run by run like the whole group."""
    from dcukf.blocks.estimators.chunks import RunChunks

    model, sensors, nodes, x0, P0, ys = network()
    opts = {"mean": "information", "stale": "propagate", "horizon": 3}
    whole = build_group("info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    parts = build_group(
        "info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts, chunk=2
    )
    assert isinstance(parts, RunChunks) and parts.horizon == 3 and parts.stale == "propagate"
    parts.limit_history(2)
    xa, Pa = drive(whole, ys)
    xb, Pb = drive(parts, ys)
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(Pa, Pb)
