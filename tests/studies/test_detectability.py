"""``dcukf check``: ranks, nominal Gramian floors and the H-infinity feasibility report."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.studies.detectability import check_scenario
from dcukf.commands.cli import main
from dcukf.cosim.run.resolve import load_scenario


def test_three_inertia_figures():
    rep = check_scenario("three_inertia_multirate", window=8, error_map=False)
    assert [rep.local_ranks[v] for v in (1, 2, 3, 4)] == [4, 3, 4, 5]
    assert rep.collective_rank == 5
    v = np.array([1.0, 0, 1, 0, 1, 0]) / np.sqrt(3)
    assert rep.invisible.shape == (6, 1)
    assert abs(abs(float(rep.invisible[:, 0] @ v)) - 1) < 1e-9
    # collectively detectable on the quotient, not on the full space
    assert all(rep.floor[n] > 1.0 for n in rep.nodes)
    assert all(abs(rep.floor_full[n]) < 1e-8 for n in rep.nodes)
    assert min(rep.floor, key=rep.floor.get) == 4
    kind, text = rep.assumptions["hinf"]  # the kind's own assumptions (hinf: Assumption 2), asked of every kind
    assert kind == "hinf" and "cannot hold" in text
    assert set(rep.assumptions) == {"hinf"}  # the other kinds state none
    # the paper is cited by its numbering (Remark 2 = rem:hinfquot), never by a LaTeX label
    assert "Remark 2 of the paper" in text and "hinfquot" not in rep.format()


def test_single_rate_floor_exceeds_multirate():
    """Sampling every tick accumulates more information over the same window than the 3:2 schedule."""
    single = check_scenario("three_inertia_single_rate", window=8, error_map=False)
    multi = check_scenario("three_inertia_multirate", window=8, error_map=False)
    assert all(single.floor[n] > multi.floor[n] for n in single.nodes)


def test_hinf_margin_reported_for_detectable_plant(tmp_path, capsys):
    text = load_scenario("wac_single_rate").text
    text += '\n[[estimators]]\nname = "hinf"\nkind = "hinf"\noptions = { theta = 50.0 }\n'
    path = tmp_path / "wac_hinf.toml"
    path.write_text(text)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "hinf 'hinf': theta = 50" in out and "p0 =" in out
    assert "collective: rank 2 of 2" in out
    assert "error map on the quotient: not computed: the model is 'twin', not linear" in out


def _quotient_kf_radius(setup) -> float:
    """Known answer: the centralized filter's quotient blocks are the Kalman filter of the quotient model
    (U^T A U, H U, U^T Q U, R) (the paper's Corollary 2 (i)); its steady-state closed loop (I - K H_q) A_q."""
    import scipy.linalg
    from dcukf import quotient

    sc = setup.scenario
    Pi = quotient.projector(sc.metrics.invisible, n=sc.n)
    w, vecs = np.linalg.eigh(Pi)
    U = vecs[:, w > 0.5]
    A = np.asarray(setup.model.linearize(np.zeros(sc.n)))
    H = np.vstack([np.atleast_2d(setup.sensor_models[s.name].jacobian(np.zeros(sc.n))) for s in sc.sensors])
    R = scipy.linalg.block_diag(*[setup.sensor_models[s.name].R for s in sc.sensors])
    Aq, Hq, Qq = U.T @ A @ U, H @ U, U.T @ setup.model.Q @ U
    P = scipy.linalg.solve_discrete_are(Aq.T, Hq.T, Qq, R)
    K = P @ Hq.T @ np.linalg.inv(Hq @ P @ Hq.T + R)
    return float(max(abs(np.linalg.eigvals((np.eye(U.shape[1]) - K @ Hq) @ Aq))))


def test_error_map_radius_has_the_known_answer():
    from dcukf.studies.detectability import error_map_radii
    from dcukf.cosim.run.assembly import assemble

    setup = assemble(load_scenario("three_inertia_single_rate"))
    try:
        (r,) = error_map_radii(setup, at_tick=600, estimators=["centralized"])
        assert r.steps == 1 and r.settled and r.invariant_dim == 1  # the common drift along v is unseen
        assert r.per_tick == pytest.approx(_quotient_kf_radius(setup), abs=1e-6)
    finally:
        setup.close()


def test_state_only_error_map_is_stable_on_the_quotient():
    """Issue 13's independent figure: state-only diffusion on the 3:2 schedule, per-tick radius about 0.992;
    isolated filters keep a neutral mode (the locally invisible common velocity)."""
    from dcukf.studies.detectability import error_map_radii
    from dcukf.cosim.run.assembly import assemble

    setup = assemble(load_scenario("three_inertia_multirate"))
    try:
        got = {r.name: r for r in error_map_radii(setup, at_tick=1200, estimators=["isolated", "state_diffusion"])}
    finally:
        setup.close()
    assert got["state_diffusion"].steps == 6 and got["state_diffusion"].settled
    assert got["state_diffusion"].per_tick == pytest.approx(0.9922, abs=5e-4)
    assert got["isolated"].per_tick == pytest.approx(1.0, abs=1e-5)


def test_a_detectable_scenario_has_no_numerically_zero_floor():
    rep = check_scenario("three_inertia_multirate", window=8, error_map=False)
    assert rep.numerically_zero() == [] and rep.longer is None
    assert all(rep.floor_scale[v] > rep.floor[v] > 0 for v in rep.nodes)
    assert "NOT SHOWN" not in rep.format()


def test_too_short_a_window_is_flagged_and_the_window_that_shows_it_suggested():
    """N = 1: one tick's information has the rank of the sensors sampled then, so every projected floor is zero
    to working precision; doubling the window finds the one that shows collective detectability, and that
    window's floors are the ones ``check --window`` prints there."""
    rep = check_scenario("three_inertia_multirate", window=1, error_map=False)
    assert rep.numerically_zero() == rep.nodes
    assert rep.longer is not None
    shown = {v: rep.longer.shown(v) for v in rep.nodes}
    assert all(N is not None and N <= 8 for N in shown.values())
    text = rep.format()
    assert "NOT SHOWN over this window (numerically zero)" in text
    suggested = max(shown.values())
    assert f"suggested window: dcukf check --window {suggested}" in text
    again = check_scenario("three_inertia_multirate", window=suggested, error_map=False)
    assert again.numerically_zero() == []
    for v in rep.nodes:  # the doubling's floor at that window is the windowed Gramian's
        i = rep.longer.windows.index(suggested)
        assert rep.longer.floor[v][i] == pytest.approx(again.floor[v], rel=1e-9)


def _edges(tmp_path, edges: str):
    text = load_scenario("three_inertia_multirate").text.replace(
        "edges = [[1, 2], [1, 3], [2, 3], [3, 4]]", f"edges = {edges}"
    )
    path = tmp_path / "variant.toml"
    path.write_text(text)
    return check_scenario(str(path), window=8, error_map=False)


def test_an_undetectable_neighbourhood_is_not_shown_by_any_window(tmp_path):
    """Node 1 with only neighbour 3 (sensors s1, s3) does not see every quotient coordinate: its floor is zero
    to working precision (about 1e-17 of the Gramian's scale) whatever the window up to the horizon, and check
    says so; node 2 with only neighbour 3 has a weak but real floor (about 4e-9 of the scale), not flagged."""
    rep = _edges(tmp_path, "[[1, 3], [2, 3], [3, 4]]")
    assert rep.numerically_zero() == [1]
    assert abs(rep.floor[1]) < 1e-15 * rep.floor_scale[1]
    assert 0 < rep.floor[2] < 1e-6 * rep.floor_scale[2]
    assert rep.longer is not None and rep.longer.shown(1) is None
    assert rep.longer.windows[-1] <= rep.longer.bound == 1200
    assert "node 1: not shown by any window up to" in rep.format()
    assert "suggested window" not in rep.format()


def test_phase_gramians_equal_the_windowed_gramian():
    from dcukf.cosim.campaign import observability
    from dcukf.studies.detectability import phase_gramians

    rng = np.random.default_rng(4)
    n, L, c, N = 4, 2, 3, 11
    F = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    H = rng.standard_normal((L, c, 1, n))
    Jp = np.swapaxes(H, -1, -2) @ H  # (L, c, n, n) one period, rank 1 each
    T = N + 2 * c
    Jt = np.stack([Jp[:, t % c] for t in range(T)], axis=1)
    G = observability.windowed_gramian(np.broadcast_to(F, (L, T, n, n)), Jt, N)
    Gp = phase_gramians(F, Jp, N)
    for t in range(N - 1, T):
        np.testing.assert_allclose(Gp[:, t % c], G[:, t], rtol=1e-10, atol=1e-12 * np.abs(G[:, t]).max())
