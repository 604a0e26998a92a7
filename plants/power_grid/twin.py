"""Numpy twin of the ``power_grid_*`` plants: the classical swing-equation model of a transmission network
(our reconstruction from the ANDES dynamic test cases; see ``docs/benchmarks.md``, section B3).

One plant per case, because the state count depends on it: ``power_grid_14`` (IEEE 14-bus, 5 machines,
n = 10), ``power_grid_39`` (IEEE 39-bus, 10 machines, n = 20), ``power_grid_npcc`` (NPCC 140-bus, 48
machines, n = 96). The case data (``cases/<case>.json``, written by ``make_cases.py`` from ANDES) hold each
machine's inertia M_i = 2 H_i [s], damping D_i [p.u. power per p.u. speed], mechanical power P_m,i [p.u.],
internal EMF magnitude E_i [p.u.] behind its transient reactance x'_d and equilibrium angle delta_i0 [rad],
and the Kron-reduced admittance Y_red = G + jB [p.u.] between the internal nodes (system base).

State, interleaved per machine (n = 2 m): x = [delta_1, omega_1, ..., delta_m, omega_m] with

- delta_i [rad]: rotor angle of machine i in the frame rotating at the synchronous speed omega_s = 2 pi f_0
  (f_0 = 60 Hz in all three cases);
- omega_i [rad/s]: rotor speed deviation, omega_s times the per-unit speed deviation (omega_i = 0 at
  synchronous speed).

Equations (process noise w is added to every derivative by the FMU glue and by ``f``):

    d delta_i / dt = omega_i
    (M_i / omega_s) d omega_i / dt = P_m,i - P_e,i(delta) - D_i omega_i / omega_s
    P_e,i(delta) = sum_j E_i E_j (G_ij cos(delta_i - delta_j) + B_ij sin(delta_i - delta_j))   (j = i included)

computed in matrix form with c = E cos(delta), s = E sin(delta): P_e = c (G c - B s) + s (G s + B c), so one
evaluation costs O(m) sines and cosines and four matrix-vector sums, vectorized over any leading batch shape.
M_i, D_i and P_m,i are the FMU's tunable parameters ``M<i>``, ``D<i>``, ``Pm<i>`` (defaults from the case);
E, G, B and omega_s are the network, fixed per case (a generated C table, ``power_grid_case.h``). At the
defaults, (delta_0, omega = 0) is an exact equilibrium (P_m = P_e(delta_0), see ``make_cases.py``). The
dynamics depend only on angle differences, so the common angle (delta_i + c for all i) is invisible to every
sensor channel: V = span([1, 0, 1, 0, ...]).

Sensor channels (PMU-style):

- ``h_delta<i>_1`` = delta_i - delta_1 [rad], i = 2..m: rotor angle relative to the reference machine 1;
- ``h_omega<i>`` = omega_i [rad/s]: speed deviation;
- ``h_pe<i>`` = P_e,i [p.u.]: electrical power output (nonlinear in the angles).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from dcukf.plants.errors import PlantError
from dcukf.plants.spec import Channel, ChannelFamily, PlantSpec, Variable

CASE_DIR = Path(__file__).resolve().parent / "cases"
#: built-in plant name -> case file stem
CASES = {"power_grid_14": "ieee14", "power_grid_39": "ieee39", "power_grid_npcc": "npcc"}
GENERATED_HEADER = "power_grid_case.h"
#: how ``SwingEquations`` evaluates: "auto" the numba kernels of ``compiled.py`` where numba imports, "numpy" the
#: reference; the environment variable ``DCUKF_KERNEL=numpy`` selects the reference everywhere (``compiled.ENV``)
KERNELS = ("auto", "numpy")


@dataclass(frozen=True, eq=False)
class Case:
    """One case's data: per machine (m,) ``M`` [s], ``D`` [p.u.], ``Pm`` [p.u.], ``E`` [p.u.], ``delta0``
    [rad], ``names``; ``G``, ``B`` (m, m) [p.u.]: Y_red = G + jB; ``omega_s`` [rad/s]; ``source`` (the ANDES
    version and case file) and ``title``."""

    name: str
    title: str
    source: Mapping[str, str]
    names: tuple[str, ...]
    M: np.ndarray
    D: np.ndarray
    Pm: np.ndarray
    E: np.ndarray
    delta0: np.ndarray
    G: np.ndarray
    B: np.ndarray
    omega_s: float

    @property
    def m(self) -> int:
        """Number of machines."""
        return len(self.names)

    @property
    def x0(self) -> np.ndarray:
        """(2 m,) the equilibrium state [delta_0, 0] interleaved."""
        x = np.zeros(2 * self.m)
        x[0::2] = self.delta0
        return x


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@lru_cache(maxsize=None)
def load_case(stem: str) -> Case:
    """The case ``cases/<stem>.json`` (``ieee14``, ``ieee39``, ``npcc``), checked for shapes and finiteness."""
    path = CASE_DIR / f"{stem}.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlantError(f"cannot read the power-grid case file '{path}': {exc}") from exc
    ms = data["machines"]
    m = len(ms)
    arrays = {k: _ro([d[k] for d in ms]) for k in ("M", "D", "Pm", "E", "delta0")}
    G, B = _ro(data["G"]), _ro(data["B"])
    if G.shape != (m, m) or B.shape != (m, m):
        raise PlantError(
            f"case file '{path}': G and B must be {m} x {m} (one row per machine), got {G.shape}, {B.shape}"
        )
    if not all(np.all(np.isfinite(a)) for a in (*arrays.values(), G, B)) or np.any(arrays["M"] <= 0):
        raise PlantError(f"case file '{path}': non-finite values or an inertia M <= 0")
    return Case(
        name=stem,
        title=data["title"],
        source=dict(data["source"]),
        names=tuple(d["name"] for d in ms),
        G=G,
        B=B,
        omega_s=2.0 * np.pi * float(data["frequency_hz"]),
        **arrays,
    )


class SwingEquations:
    """The vector field of one case: ``f(x (..., n), u=None, w (..., n) | None, params) -> dx/dt (..., n)``.

    ``params`` holds ``M<i>``, ``D<i>``, ``Pm<i>`` (missing names take the case's values); the arrays made from
    it are cached for the last mapping seen (compared by content), so a filter calling f with the same
    parameters at every RK4 stage does not rebuild them. ``kernel``: "auto" evaluates f and P_e with the numba
    kernels of :mod:`plants.power_grid.compiled` where they are available (equal to the numpy code to 1e-12, and
    like it the same to the last bit whatever batch a point is in), "numpy" always with the numpy reference.
    """

    def __init__(self, case: Case, kernel: str = "auto"):
        if kernel not in KERNELS:
            raise PlantError(
                f"swing equations of case '{case.name}': kernel = {kernel!r}; valid: "
                f"{', '.join(repr(k) for k in KERNELS)}"
            )
        self.case = case
        self.kernel = kernel
        m = case.m
        self.param_names = tuple(f"{k}{i + 1}" for k in ("M", "D", "Pm") for i in range(m))
        self._defaults = np.concatenate([case.M, case.D, case.Pm])
        self._cache: tuple[tuple, np.ndarray] = ((), self._defaults)
        # writable contiguous copies: the kernels are compiled (and cached) for one array type only
        self._E = np.array(case.E)
        self._GT = np.array(case.G.T, order="C")
        self._BT = np.array(case.B.T, order="C")

    def compiled(self):
        """The numba kernels (``plants.power_grid.compiled``) this instance runs, or None: the numpy reference
        (``kernel = "numpy"``, ``DCUKF_KERNEL=numpy``, or numba not importable)."""
        if self.kernel == "numpy":
            return None
        from dcukf.plants.power_grid import compiled

        return compiled.load()

    def parameters(self, params: Mapping[str, float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, D, Pm), each (m,), from ``params`` (case values where a name is missing)."""
        m = self.case.m
        if not params:
            v = self._defaults
        else:
            snap = tuple(params.items())
            key, v = self._cache
            if snap != key:
                v = np.array([params.get(k, d) for k, d in zip(self.param_names, self._defaults)], dtype=np.float64)
                self._cache = (snap, v)
        return v[:m], v[m : 2 * m], v[2 * m :]

    def electrical_power(self, x: np.ndarray) -> np.ndarray:
        """P_e (..., m) [p.u.] of the machines at states x (..., n).

        The products G c etc. are ``np.einsum`` sums, not BLAS matrix products: each point's result is then the
        same to the last bit whatever batch it is computed in (BLAS kernels change their summation order with
        the matrix shape), which keeps run k of a campaign identical for every batch size.
        """
        x = np.asarray(x, dtype=np.float64)
        k = self.compiled()
        if k is not None:
            X = np.ascontiguousarray(x.reshape(-1, x.shape[-1]))
            out = k.electrical_power(X, self._E, self._GT, self._BT, np.empty((X.shape[0], self.case.m)))
            return out.reshape(x.shape[:-1] + (self.case.m,))
        return self.electrical_power_numpy(x)

    def electrical_power_numpy(self, x: np.ndarray) -> np.ndarray:
        """:meth:`electrical_power` in numpy (the reference of the compiled kernel)."""
        x = np.asarray(x, dtype=np.float64)
        delta = x[..., 0::2]
        c = self.case.E * np.cos(delta)
        s = self.case.E * np.sin(delta)
        G, B = self.case.G, self.case.B

        def mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
            return np.einsum("ij,...j->...i", A, v)

        return c * (mv(G, c) - mv(B, s)) + s * (mv(G, s) + mv(B, c))

    def __call__(
        self,
        x: np.ndarray,
        u: np.ndarray | None = None,
        w: np.ndarray | None = None,
        params: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        """dx/dt (..., n) at x (..., n); ``u`` is unused (no known inputs), ``w`` (..., n) is added."""
        x = np.asarray(x, dtype=np.float64)
        M, D, Pm = self.parameters(params)
        k = self.compiled()
        if k is not None:
            X = np.ascontiguousarray(x.reshape(-1, x.shape[-1]))
            dx = k.field(
                X,
                self._E,
                self._GT,
                self._BT,
                self.case.omega_s,
                M,
                D,
                Pm,
                np.empty((X.shape[0], self.case.m)),
                np.empty_like(X),
            ).reshape(x.shape)
            return dx if w is None else dx + w
        omega = x[..., 1::2]
        dx = np.empty_like(x)
        dx[..., 0::2] = omega
        dx[..., 1::2] = self.case.omega_s * (Pm - self.electrical_power(x)) / M - D * omega / M
        if w is not None:
            dx = dx + w
        return dx

    def jacobian(self, x: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
        """df/dx (n, n) at one state x (n,) (the linearization, e.g. for the modes at the equilibrium)."""
        x = np.asarray(x, dtype=np.float64)
        case, m = self.case, self.case.m
        M, D, _ = self.parameters(params)
        delta = x[0::2]
        dd = delta[:, None] - delta[None, :]
        EE = case.E[:, None] * case.E[None, :]
        K = EE * (case.G * np.sin(dd) - case.B * np.cos(dd))  # dPe_i/ddelta_j for j != i
        np.fill_diagonal(K, 0.0)
        K -= np.diag(K.sum(axis=1))  # dPe_i/ddelta_i = -sum_{j != i} dPe_i/ddelta_j
        J = np.zeros((2 * m, 2 * m))
        idx = np.arange(m)
        J[2 * idx, 2 * idx + 1] = 1.0
        J[1::2, 0::2] = -(case.omega_s / M)[:, None] * K
        J[2 * idx + 1, 2 * idx + 1] = -D / M
        return J


def _channels(case: Case, swing: SwingEquations) -> tuple[Channel, ...]:
    """The PMU channels: angle differences and speeds linear in the state (their rows), the electrical powers
    one family (every machine's P_e from one evaluation of ``electrical_power``)."""

    def angle(i: int):
        return lambda x, params=None: np.asarray(x)[..., 2 * i] - np.asarray(x)[..., 0]

    def speed(i: int):
        return lambda x, params=None: np.asarray(x, dtype=np.float64)[..., 2 * i + 1]

    def power(i: int):
        return lambda x, params=None: swing.electrical_power(x)[..., i]

    def unit_row(*entries: tuple[int, float]) -> tuple[float, ...]:
        r = np.zeros(2 * m)
        for k, v in entries:
            r[k] = v
        return tuple(float(v) for v in r)

    m = case.m
    powers = ChannelFamily(
        "electrical_power", lambda x, params=None: swing.electrical_power(x), tuple(f"h_pe{i + 1}" for i in range(m))
    )
    out = [
        Channel(
            f"h_delta{i + 1}_1",
            angle(i),
            "rad",
            f"delta{i + 1} - delta1: rotor angle of machine {i + 1} ({case.names[i]}) relative to machine 1",
            row=unit_row((2 * i, 1.0), (0, -1.0)),
        )
        for i in range(1, m)
    ]
    out += [
        Channel(
            f"h_omega{i + 1}",
            speed(i),
            "rad/s",
            f"omega{i + 1}: speed deviation of machine {i + 1}",
            row=unit_row((2 * i + 1, 1.0)),
        )
        for i in range(m)
    ]
    out += [
        Channel(f"h_pe{i + 1}", power(i), "", f"electrical power of machine {i + 1} [p.u.]", family=powers)
        for i in range(m)
    ]
    return tuple(out)


def _c_list(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "}"


def case_header(spec: PlantSpec, case: Case) -> str:
    """The generated C table of ``case`` for the FMU of ``spec`` (``power_grid_case.h``): sizes, parameter and
    channel offsets in ``spec``'s layout, omega_s, E, G and B with every digit of the float64 values."""
    m = case.m
    pnames = [p.name for p in spec.params]
    cnames = list(spec.channel_names)
    offsets = {}
    for macro, first, names, layout in (
        ("PG_P_M", "M1", [f"M{i + 1}" for i in range(m)], pnames),
        ("PG_P_D", "D1", [f"D{i + 1}" for i in range(m)], pnames),
        ("PG_P_PM", "Pm1", [f"Pm{i + 1}" for i in range(m)], pnames),
        ("PG_Y_DELTA", "h_delta2_1", [f"h_delta{i + 1}_1" for i in range(1, m)], cnames),
        ("PG_Y_OMEGA", "h_omega1", [f"h_omega{i + 1}" for i in range(m)], cnames),
        ("PG_Y_PE", "h_pe1", [f"h_pe{i + 1}" for i in range(m)], cnames),
    ):
        k = layout.index(first) if names else 0
        if layout[k : k + len(names)] != names:  # the C loops index these blocks by offset
            raise PlantError(f"plant '{spec.name}': {first}.. are not contiguous in the spec")
        offsets[macro] = k
    width = max(len(f"M{m} must be > 0 s") + 1, 8)
    messages = ", ".join(f'"M{i + 1} must be > 0 s"' for i in range(m))
    lines = [
        f"/* Generated by plants/power_grid/twin.py from cases/{case.name}.json ({case.title}; "
        f"{case.source.get('package')} {case.source.get('version')}, {case.source.get('case_file')}). "
        "Do not edit. */",
        "#ifndef POWER_GRID_CASE_H",
        "#define POWER_GRID_CASE_H",
        "",
        f"#define PG_M {m}  /* machines; NX = 2 PG_M */",
        f"#define PG_OMEGA_S {case.omega_s!r}  /* synchronous speed [rad/s] */",
        *(f"#define {k} {v}" for k, v in offsets.items()),
        "",
        "/* internal EMF magnitudes [p.u.] and the Kron-reduced admittance Y_red = G + jB [p.u.], row-major */",
        f"static const double PG_E[PG_M] = {_c_list(case.E)};",
        f"static const double PG_G[PG_M * PG_M] = {_c_list(case.G)};",
        f"static const double PG_B[PG_M * PG_M] = {_c_list(case.B)};",
        f"static const char PG_M_MESSAGE[PG_M][{width}] = {{{messages}}};",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def make_spec(name: str) -> PlantSpec:
    """The ``PlantSpec`` of built-in plant ``name`` (a key of ``CASES``)."""
    case = load_case(CASES[name])
    swing = SwingEquations(case)
    m = case.m
    states = []
    for i in range(m):
        states.append(
            Variable(
                f"delta{i + 1}",
                float(case.delta0[i]),
                "rad",
                f"rotor angle of machine {i + 1} ({case.names[i]}) in the synchronous frame",
            )
        )
        states.append(Variable(f"omega{i + 1}", 0.0, "rad/s", f"speed deviation of machine {i + 1}"))
    params = [
        Variable(f"M{i + 1}", float(case.M[i]), "s", f"inertia M = 2H of machine {i + 1} (system base)", positive=True)
        for i in range(m)
    ]
    params += [
        Variable(f"D{i + 1}", float(case.D[i]), "", f"damping of machine {i + 1} [p.u. power / p.u. speed]")
        for i in range(m)
    ]
    params += [
        Variable(f"Pm{i + 1}", float(case.Pm[i]), "", f"mechanical power of machine {i + 1} [p.u.]") for i in range(m)
    ]
    holder: list[PlantSpec] = []
    spec = PlantSpec(
        name=name,
        description=f"{case.title}: classical swing-equation model, {m} machines (our reconstruction from the "
        f"ANDES {case.source.get('version')} case {case.source.get('case_file')})",
        states=tuple(states),
        inputs=(),
        params=tuple(params),
        channels=_channels(case, swing),
        f=swing,
        source_dir=Path(__file__).resolve().parent,
        generated_sources=lambda: {GENERATED_HEADER: case_header(holder[0], case)},
    )
    holder.append(spec)
    return spec


@lru_cache(maxsize=None)
def spec(name: str) -> PlantSpec:
    """The (cached) ``PlantSpec`` of built-in plant ``name``."""
    return make_spec(name)


def specs() -> dict[str, PlantSpec]:
    """Every power-grid plant by name."""
    return {nm: spec(nm) for nm in CASES}
