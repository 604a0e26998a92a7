"""Regenerate the power-grid case files ``plants/power_grid/cases/<case>.json`` from the ANDES test cases.

Run OFFLINE, once, by a developer (ANDES is not a dependency of dcukf; the JSON files it writes are):

    python3 -m venv /tmp/andes-venv && /tmp/andes-venv/bin/pip install andes==2.0.0
    /tmp/andes-venv/bin/python plants/power_grid/make_cases.py            # all cases
    /tmp/andes-venv/bin/python plants/power_grid/make_cases.py ieee14     # one case

For each case the script

1. loads the ANDES case file (``andes.get_case``) and runs its power flow (Newton-Raphson, ANDES defaults);
2. builds the bus admittance matrix Y_bus of the lines, transformers and shunts (``System.build_ybus``), adds
   each PQ load as a constant admittance (P_L - j Q_L) / |V|^2 at its power-flow voltage (ANDES' own
   ``pq2z`` conversion at the start of a time-domain simulation) and each static generator that has no
   synchronous machine as a negative one;
3. puts every synchronous machine (GENROU or GENCLS) behind its transient impedance z_i = r_a + j x'_d: its
   terminal current I_i = conj((P_g + j Q_g) / V_k) (the machine's share ``gammap``/``gammaq`` of its static
   generator's power-flow output) gives the internal EMF E_i = V_k + z_i I_i (magnitude |E_i|, angle delta_i0);
4. Kron-reduces the augmented network [[Y_bus + Y_L + diag(1/z) on the machine buses, -1/z], [-1/z^T,
   diag(1/z)]] to the internal nodes: Y_red = Y_ii - Y_ib Y_bb^-1 Y_bi = G + j B (machines x machines);
5. sets P_m,i = P_e,i(delta_0) = sum_j E_i E_j (G_ij cos(delta_i0 - delta_j0) + B_ij sin(delta_i0 - delta_j0)),
   so that (delta_0, omega = 0) is an exact equilibrium of the classical model (the difference to the
   power-flow generation P_g + r_a |I|^2 is recorded as ``check.max_pe_vs_pf``);
6. keeps the case's inertia M_i = 2 H_i and damping D_i (system base, as ANDES converts them); where the case
   gives D_i = 0 (every GENROU machine of these cases), it sets D_i = M_i / 2, the ratio the NPCC case's own
   classical (GENCLS) machines use (``D_source`` says which machines got it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

#: case name -> (ANDES case file, human name)
CASES = {
    "ieee14": ("ieee14/ieee14.json", "IEEE 14-bus system"),
    "ieee39": ("ieee39/ieee39_full.xlsx", "IEEE 39-bus (New England) system"),
    "npcc": ("npcc/npcc.xlsx", "NPCC 140-bus system"),
}
MACHINE_MODELS = ("GENCLS", "GENROU")
ADDED_DAMPING_RATIO = 0.5  # D_i = 0.5 M_i where the case gives D_i = 0 (NPCC's GENCLS machines: D = M / 2)
OUT_DIR = Path(__file__).resolve().parent / "cases"


def _kvx_dense(sp) -> np.ndarray:
    """A kvxopt sparse matrix (what ANDES builds) as a dense complex numpy array."""
    from kvxopt import matrix

    return np.array(matrix(sp))


def build_case(name: str) -> dict:
    """The case file's content for ``name`` (see the module docstring for the method)."""
    import andes

    andes.config_logger(stream_level=40)
    case_file, title = CASES[name]
    ss = andes.load(andes.get_case(case_file), setup=True, no_output=True, default_config=True)
    if not ss.PFlow.run() or not ss.PFlow.converged:
        raise RuntimeError(f"{case_file}: the power flow did not converge")
    nb = ss.Bus.n
    bus_pos = {idx: i for i, idx in enumerate(ss.Bus.idx.v)}
    V = np.asarray(ss.Bus.v.v) * np.exp(1j * np.asarray(ss.Bus.a.v))
    Y = _kvx_dense(ss.build_ybus())

    # static generators: idx -> (bus position, P, Q) after the power flow
    static: dict[object, tuple[int, float, float]] = {}
    for model in (ss.PV, ss.Slack):
        for k, idx in enumerate(model.idx.v):
            if model.u.v[k]:
                static[idx] = (bus_pos[model.bus.v[k]], float(model.p.v[k]), float(model.q.v[k]))
    # power-flow mismatch of the network model used here (a check of Y_bus): S_inj = V conj(Y V) = S_gen - S_load
    S_net = np.zeros(nb, dtype=complex)
    for pos, p, q in static.values():
        S_net[pos] += p + 1j * q
    for k in range(ss.PQ.n):
        if ss.PQ.u.v[k]:
            S_net[bus_pos[ss.PQ.bus.v[k]]] -= ss.PQ.p0.v[k] + 1j * ss.PQ.q0.v[k]
    pf_mismatch = float(np.max(np.abs(V * np.conj(Y @ V) - S_net)))

    machines = []
    for mname in MACHINE_MODELS:
        m = ss.models[mname]
        for k in range(m.n):
            if not m.u.v[k]:
                continue
            pos, p_s, q_s = static[m.gen.v[k]]
            machines.append(
                dict(
                    name=str(m.idx.v[k]),
                    model=mname,
                    bus=int(m.bus.v[k]),
                    bus_pos=pos,
                    gen=str(m.gen.v[k]),
                    P_g=p_s * float(m.gammap.v[k]),
                    Q_g=q_s * float(m.gammaq.v[k]),
                    M=float(m.M.v[k]),
                    D_case=float(m.D.v[k]),
                    xd1=float(m.xd1.v[k]),
                    ra=float(m.ra.v[k]),
                )
            )
    machines.sort(key=lambda d: (d["bus"], d["name"]))
    with_machine = {d["gen"] for d in machines}
    Y_aug_bb = Y.copy()
    for k in range(ss.PQ.n):  # loads as constant admittances at their power-flow voltage
        if ss.PQ.u.v[k]:
            i = bus_pos[ss.PQ.bus.v[k]]
            Y_aug_bb[i, i] += (ss.PQ.p0.v[k] - 1j * ss.PQ.q0.v[k]) / abs(V[i]) ** 2
    orphans = []
    for idx, (pos, p, q) in static.items():  # a static generator without a machine: a negative load
        if str(idx) not in with_machine:
            orphans.append(str(idx))
            Y_aug_bb[pos, pos] -= (p - 1j * q) / abs(V[pos]) ** 2

    nm = len(machines)
    z = np.array([d["ra"] + 1j * d["xd1"] for d in machines])
    y = 1.0 / z
    Y_ib = np.zeros((nm, nb), dtype=complex)
    E = np.zeros(nm, dtype=complex)
    for i, d in enumerate(machines):
        k = d["bus_pos"]
        Y_aug_bb[k, k] += y[i]
        Y_ib[i, k] = -y[i]
        current = np.conj((d["P_g"] + 1j * d["Q_g"]) / V[k])
        E[i] = V[k] + z[i] * current
    Y_ii = np.diag(y)
    Y_red = Y_ii - Y_ib @ np.linalg.solve(Y_aug_bb, Y_ib.T)
    G, B = Y_red.real, Y_red.imag
    Emag, delta0 = np.abs(E), np.angle(E)
    dd = delta0[:, None] - delta0[None, :]
    Pe = Emag * np.sum(Emag[None, :] * (G * np.cos(dd) + B * np.sin(dd)), axis=1)
    P_pf = (
        np.array([d["P_g"] for d in machines])
        + z.real * np.abs(np.array([np.conj((d["P_g"] + 1j * d["Q_g"]) / V[d["bus_pos"]]) for d in machines])) ** 2
    )

    out_machines = []
    for i, d in enumerate(machines):
        D = d["D_case"] if d["D_case"] > 0 else ADDED_DAMPING_RATIO * d["M"]
        out_machines.append(
            {
                "name": d["name"],
                "model": d["model"],
                "bus": d["bus"],
                "M": d["M"],
                "D": D,
                "D_source": "case" if d["D_case"] > 0 else f"added: {ADDED_DAMPING_RATIO} M (case gives D = 0)",
                "xd1": d["xd1"],
                "ra": d["ra"],
                "P_g": d["P_g"],
                "Q_g": d["Q_g"],
                "E": float(Emag[i]),
                "delta0": float(delta0[i]),
                "Pm": float(Pe[i]),
            }
        )
    return {
        "case": name,
        "title": title,
        "source": {
            "package": "andes",
            "version": andes.__version__,
            "case_file": case_file,
            "generator": "plants/power_grid/make_cases.py",
        },
        "units": {
            "power": f"p.u. on {ss.config.mva} MVA",
            "M": "s (M = 2H, system base)",
            "D": "p.u. power per p.u. speed (system base)",
            "angle": "rad",
            "admittance": "p.u.",
        },
        "base_mva": float(ss.config.mva),
        "frequency_hz": float(ss.config.freq),
        "method": (
            "power flow (ANDES Newton-Raphson); PQ loads -> constant admittance (P - jQ)/|V|^2 at the "
            "power-flow voltage; static generators without a machine -> negative admittance; machines "
            "behind z = ra + j xd1 with E = V + z conj(S/V); Kron reduction of the augmented network "
            "to the internal nodes Y_red = Y_ii - Y_ib Y_bb^-1 Y_bi = G + jB; Pm = Pe(delta0)"
        ),
        "damping": (
            f"D_i = {ADDED_DAMPING_RATIO} M_i where the case gives D_i = 0 (the ratio of the NPCC "
            "case's GENCLS machines)"
        ),
        "static_generators_without_machine": orphans,
        "check": {"power_flow_mismatch": pf_mismatch, "max_pe_vs_pf": float(np.max(np.abs(Pe - P_pf)))},
        "machines": out_machines,
        "G": G.tolist(),
        "B": B.tolist(),
    }


def write_case(name: str, out_dir: Path = OUT_DIR) -> Path:
    data = build_case(name)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    text = json.dumps(data, indent=1)
    path.write_text(text + "\n", encoding="utf-8")
    return path


def main(argv: list[str]) -> int:
    names = argv or list(CASES)
    for nm in names:
        if nm not in CASES:
            print(f"unknown case '{nm}'; valid: {', '.join(CASES)}", file=sys.stderr)
            return 2
    for nm in names:
        p = write_case(nm)
        d = json.loads(p.read_text())
        print(
            f"{p}: {len(d['machines'])} machines, power-flow mismatch {d['check']['power_flow_mismatch']:.2e}, "
            f"max |Pe - P_pf| {d['check']['max_pe_vs_pf']:.2e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
