"""Compiled node groups: the numpy groups of ``isolated``, ``state_diffusion``, ``info_diffusion``,
``wac_ukf`` and ``centralized`` with their tick stages run by the numba kernels of :mod:`blocks.kernels` (one
pass per node-run per stage). ``subspace`` and ``hinf`` have none yet (they run their numpy groups).

A compiled group *is* its numpy group (a subclass): the same state (x (B, L, n) and the covariance
:class:`blocks.linalg.Factor`, here always with L^{-1} and P^{-1} known), the same failure handling (a run
whose covariance stops being positive definite is marked diverged with the same :class:`blocks.ports.Failure`
and keeps its last accepted estimate), the same diagnostics and ports. Only these stages are compiled:

- ``predict``: every process model with n <= ``MAX_N`` and m = 1 or the ``per_period`` reading: a
  ``LinearModel`` entirely compiled; any other (the nonlinear twins, a Model Exchange FMU, a user's Python
  model) propagates the stacked sigma points of all nodes and runs in one Python call (its ``propagate`` or
  ``propagate_deviations``) and the kernel does the rest (moments, diagnostics, factorization);
- ``update``: linear sensors (C known), any number stacked per node (``centralized``: one sensor at a time,
  in its own order); a group with a nonlinear sensor updates through the inherited numpy code (said in
  ``kernel_note``);
- ``exchange`` of a fresh round (no delayed link model) with the fixed combination weights (nominal or a
  time-varying graph's): the state combination, the information fusion (both means), the consensus on (x, P).

Everything else runs the inherited numpy code on the same state, so it stays correct: the rounds of a
delayed link model (stale messages), a node restart, a single node's port inbox. The numbers agree with the
numpy reference to rounding (tests/blocks/test_compiled_kernel.py: 1e-10 relative over whole runs).

Selection (:func:`select_kernel`): the estimator option ``kernel`` ('auto', 'numpy', 'compiled'), else the
environment variable ``DCUKF_KERNEL``, else 'auto' = compiled where this module supports the kind, the model
and the fusion rule, numpy otherwise. Asking for 'compiled' where it is not supported is an error
that says why (never a silent fallback); with 'auto' the group records its kernel and the reason in
``kernel`` and ``kernel_note``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.centralized import CentralizedGroup
from dcukf.blocks.estimators.info_diffusion import InfoDiffusionGroup
from dcukf.blocks.estimators.isolated import IsolatedGroup
from dcukf.blocks.estimators.state_diffusion import StateDiffusionGroup
from dcukf.blocks.estimators.wac_ukf import WACGroup
from dcukf.blocks.linalg import Factor
from dcukf.blocks.models.linear import LinearModel
from dcukf.blocks.sensors import SensorModel

KERNELS = ("auto", "numpy", "compiled")
#: the largest state dimension with a compiled kernel: the kernels are compiled per n with n a compile-time
#: constant (unrolled small loops); measured here they beat the numpy groups at n = 6 and n = 20 (4x, 4x of
#: CPU time), but each n costs a compile (n = 20: about 55 s under load) and large matrices are LAPACK's and
#: BLAS's job (NPCC, n = 96, keeps the numpy groups)
MAX_N = 24
ENV = "DCUKF_KERNEL"
_CHOL = "Cholesky factorization failed: covariance not positive definite or not finite"


class _Plan:
    """The linear update of one set of nodes with the same stacked output dimension p: nodes ``idx`` (Lg,),
    C (Lg, p, n), R (Lg, p, p), the columns of each node's samples in the layout row (Lg, p), the stacked
    sensor names (Lg,)."""

    def __init__(self, idx, C, R, cols, names):
        self.idx, self.C, self.R, self.cols, self.names = idx, C, R, cols, names
        self.pdims = (0,) * C.shape[1]  # p as a compile-time constant of the update kernel
        self.y_names = [f"y[{s}]" for s in names]
        self.S_names = [f"S[{s}]" for s in names]


class CompiledStages:
    """The compiled predict / update / fuse of a numpy group (a mixin placed before the group class)."""

    kernel = "compiled"
    kernel_note = ""

    def __init__(self, **kw):
        super().__init__(**kw)  # the numpy group's constructor (next in the MRO)
        self._kernel_setup()

    def _kernel_setup(self) -> None:
        from dcukf.blocks.kernels import warm_kernels  # imports numba (on first use only)

        warm_kernels(self.n)
        self._k_dims = (0,) * self.n
        lay = self.rule.layout(self.n)
        self._k_rule = (np.ascontiguousarray(lay.Wc), float(lay.s), int(lay.c))
        self._k_wm = np.ascontiguousarray(lay.Wm)
        self._k_linear = all(m.is_linear for m in self.sensor_models.values())
        self._k_plans: dict[bytes, list[_Plan]] = {}
        self._k_zero_drift = np.zeros((self.batch * self.L, self.n))

    # ------------------------------------------------------------------------------------------ state
    # The covariance is held either as the numpy group's Factor (``_fac``, what inherited code reads and
    # writes) or as the kernels' arrays (P, U = L^T, L^{-1}, P^{-1}); each is made from the other only when
    # asked, so a compiled stage neither builds a Factor nor unpacks one.
    @property
    def _fac(self) -> Factor:
        d = self.__dict__
        if d.get("_k_facv") is None:
            P, U, Li, Pi = d["_k_cov"]
            ones = d.get("_k_ones")
            if ones is None or ones.shape[0] != P.shape[0]:
                ones = d["_k_ones"] = np.ones(P.shape[0], dtype=bool)
            d["_k_facv"] = Factor(P, U.swapaxes(-1, -2), Pinv=Pi, Linv=Li, pmask=ones, lmask=ones)
        return d["_k_facv"]

    @_fac.setter
    def _fac(self, fac: Factor) -> None:
        self.__dict__["_k_facv"] = fac
        self.__dict__["_k_cov"] = None

    @property
    def P(self) -> np.ndarray:
        """Committed covariances (B, L, n, n)."""
        cov = self.__dict__.get("_k_cov")
        P = cov[0] if cov is not None else self._fac.P
        return P.reshape(self.batch, self.L, self.n, self.n)

    def _k_state(self):
        """(x (M, n), P, U = L^T, L^{-1}, P^{-1} (M, n, n)) of the committed estimate, contiguous."""
        cov = self.__dict__.get("_k_cov")
        if cov is None:
            f = self.__dict__["_k_facv"]
            cov = (
                f.P,
                np.ascontiguousarray(f.L.swapaxes(-1, -2)),
                np.ascontiguousarray(f.Linv),
                np.ascontiguousarray(f.Pinv),
            )
            self.__dict__["_k_cov"] = cov
        return (np.ascontiguousarray(self._x).reshape(-1, self.n),) + cov

    def _k_set(self, x, P, U, Li, Pi) -> None:
        self._x = x.reshape(self.batch, self.L, self.n)
        self.__dict__["_k_cov"] = (P, U, Li, Pi)
        self.__dict__["_k_facv"] = None

    # ------------------------------------------------------------------------------------- prediction
    def predict(self, tick: int, u: np.ndarray | None = None) -> None:
        from dcukf.blocks.kernels.unscented import predict_images, predict_linear

        model = self.model
        if model_unsupported(model) is not None:
            return super().predict(tick, u)  # a model set after construction that the kernels cannot predict
        self._begin_tick(tick)
        uu = self._input(u)
        self._u_last = None if uu is None else np.asarray(u, dtype=np.float64)
        B, L, n = self.batch, self.L, self.n
        x, P, U, Li, Pi = self._k_state()
        M = B * L
        out = [np.empty((M, n)), np.empty((M, n, n)), np.empty((M, n, n)), np.empty((M, n, n)), np.empty((M, n, n))]
        diag = self.with_diagnostics
        # diagnostics are written for every run that is not skipped; skipped runs are diverged, and
        # GroupDiagnostics shows NaN for them
        F = np.empty((M, n, n) if diag else (1, n, n))
        Sf = np.empty_like(F)
        code = np.empty(M, dtype=np.int8)
        Wc, s, c = self._k_rule
        skip = self.diverged.reshape(-1)
        if type(model) is LinearModel:
            drift = self._k_zero_drift if uu is None else np.ascontiguousarray(np.matmul(uu, model.B_d.T)[:, 0, :])
            mats = self.__dict__.get("_k_model")
            if mats is None or mats[0] is not model:
                mats = self._k_model = (model, np.ascontiguousarray(model.A_d), np.ascontiguousarray(model.Q))
            predict_linear(
                self._k_dims, x, P, U, Li, Pi, skip, mats[1], drift, mats[2], Wc, s, c, diag, *out, F, Sf, code
            )
        else:  # any other model: its images of all sigma points in one Python call, the rest compiled
            Lf = U.swapaxes(-1, -2)
            if getattr(model, "deviations", False):
                base, D = model.propagate_deviations(x, self.rule.deviations(Lf), uu)
            else:
                base, D = self._k_zero_drift, model.propagate(self.rule.points(x, Lf), uu)
            D = np.array(D, dtype=np.float64, order="C")  # own copy: centred in place
            predict_images(
                self._k_dims,
                x,
                P,
                U,
                Li,
                Pi,
                skip,
                D,
                np.ascontiguousarray(base, dtype=np.float64),
                np.ascontiguousarray(model.Q, dtype=np.float64),
                self._k_wm,
                Wc,
                s,
                c,
                diag,
                *out,
                F,
                Sf,
                code,
            )
        if code.any():
            code = code.reshape(B, L)
            self._fail(tick, "x_pred", code == 1, "non-finite state")
            self._fail(tick, "P_pred", code == 2, _CHOL)
        if diag:
            self._diag(None, F=F.reshape(B, L, n, n), Sigma_f=Sf.reshape(B, L, n, n))
        self._k_set(*out)

    # ----------------------------------------------------------------------------------------- update
    def _k_make_plan(self, rows: Sequence[tuple[int, Sequence[int]]]) -> _Plan:
        """The plan of nodes with their stacked sensors: rows (node position, layout indices of its sensors),
        every node with the same total output dimension."""
        lay = self.layout
        Cs, Rs, cols, names = [], [], [], []
        for _, sens in rows:
            ms = [self.sensor_models[lay.names[j]] for j in sens]
            Cl = np.concatenate([m.C for m in ms], axis=0)
            p = Cl.shape[0]
            Rl = np.zeros((p, p))
            o, cl = 0, []
            for j, m in zip(sens, ms):
                pj = int(lay.p[j])
                Rl[o : o + pj, o : o + pj] = m.R
                cl.extend(range(int(lay.offsets[j]), int(lay.offsets[j]) + pj))
                o += pj
            Cs.append(Cl)
            Rs.append(Rl)
            cols.append(cl)
            names.append("+".join(lay.names[j] for j in sens))
        from dcukf.blocks.kernels import warm_update

        warm_update(self.n, Cs[0].shape[0])
        return _Plan(
            np.array([r[0] for r in rows], dtype=np.int64),
            np.ascontiguousarray(np.stack(Cs)),
            np.ascontiguousarray(np.stack(Rs)),
            np.array(cols, dtype=np.int64),
            names,
        )

    def _k_plan(self, sampled: np.ndarray) -> list[_Plan]:
        """The plans of this tick's samples: the nodes with a sample, by stacked output dimension (cached per
        sampling pattern)."""
        key = sampled.tobytes()
        plans = self._k_plans.get(key)
        if plans is not None:
            return plans
        by_p: dict[int, list] = {}
        for l in range(self.L):
            sens = [int(j) for j in self.slot[l] if j >= 0 and sampled[j]]
            if sens:
                p = sum(int(self.layout.p[j]) for j in sens)
                by_p.setdefault(p, []).append((l, sens))
        plans = [self._k_make_plan(rows) for _, rows in sorted(by_p.items())]
        if len(self._k_plans) < 256:  # the sampling patterns of a scenario are few (periodic)
            self._k_plans[key] = plans
        return plans

    def update(self, tick: int, samples) -> None:
        if not self._k_linear:
            return super().update(tick, samples)  # a nonlinear sensor: the numpy update, on the same state
        self._check_tick(tick, "update")
        Y, sampled = self._frame(tick, samples)
        if self.slot.shape[1] == 0 or not sampled.any():
            return
        for plan in self._k_plan(sampled):
            self._k_update(tick, Y, plan)

    def _local_update(self, tick: int, Y: np.ndarray, grp) -> None:
        """The update of one signature group (``blocks.estimators.signatures.SignatureGroup``), compiled: what
        a group that orders its own updates (``centralized``: one sensor at a time) calls."""
        if not self._k_linear:
            return super()._local_update(tick, Y, grp)
        key = grp.idx.tobytes() + b"|" + np.ascontiguousarray(grp.sens).tobytes()
        plan = self._k_plans.get(key)
        if plan is None:
            plan = self._k_make_plan([(int(l), [int(j) for j in row]) for l, row in zip(grp.idx, grp.sens)])
            if len(self._k_plans) < 256:
                self._k_plans[key] = plan
        self._k_update(tick, Y, plan)

    def _k_update(self, tick: int, Y: np.ndarray, plan: _Plan) -> None:
        from dcukf.blocks.kernels.unscented import update_linear

        B, L, n = self.batch, self.L, self.n
        Wc, s, c = self._k_rule
        diag = self.with_diagnostics
        x, P, U, Li, Pi = self._k_state()
        Lg, p = plan.C.shape[0], plan.C.shape[1]
        y = np.ascontiguousarray(Y[:, plan.cols])
        # every node-run of the plan is written (kept where skipped or failed); the others are copied
        out = [np.empty_like(a) if Lg == L else a.copy() for a in (x, P, U, Li, Pi)]
        inno, S, nis = np.empty((B, Lg, p)), np.empty((B, Lg, p, p)), np.empty((B, Lg))  # as F in predict
        shp = (B, Lg) if diag else (1, 1)
        H, Sig, J = np.empty(shp + (p, n)), np.empty(shp + (p, p)), np.empty(shp + (n, n))
        code = np.empty((B, Lg), dtype=np.int8)
        update_linear(
            self._k_dims,
            plan.pdims,
            x,
            P,
            U,
            Li,
            Pi,
            plan.idx,
            L,
            plan.C,
            plan.R,
            y,
            self.diverged,
            Wc,
            s,
            c,
            diag,
            *out,
            inno,
            S,
            nis,
            H,
            Sig,
            J,
            code,
        )
        idx = plan.idx if Lg < L else None
        d = dict(innovation=inno, S=S, nis=nis)
        if diag:
            d.update(H=H, Sigma=Sig, J=J)
        self._diag(idx, **d)
        if code.any():
            self._fail(tick, plan.y_names, code == 1, "non-finite measurement", idx)
            self._fail(tick, plan.S_names, code == 2, "innovation covariance not positive definite", idx)
            self._fail(tick, "x_post", code == 3, "non-finite state", idx)
            self._fail(tick, "P_post", code == 4, _CHOL, idx)
        self._k_set(*out)

    # ----------------------------------------------------------------------------------------- fusion
    def _k_weights(self) -> np.ndarray:
        """The slot weights (K, B L) of this tick (a time-varying graph's, else the nominal ones)."""
        return np.ascontiguousarray(self.slot_weights(self.batch))

    def exchange(
        self, tick: int, round: int, delivered: np.ndarray, ages: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """As ``NodeGroup.exchange``; a round of this tick's messages (``ages`` None) with the fixed weights
        goes straight to the compiled fusion (every node sends: the message fields are the committed state the
        kernel reads). With a delayed link model (``ages`` given) every round is fused by the numpy code,
        so a run's numbers do not depend on which other runs of its batch had a late message that tick."""
        if ages is not None or self.rounds == 0 or not (self.fusion_rule is None or self.fusion_weights == "fixed"):
            return super().exchange(tick, round, delivered, ages)
        sent = self.__dict__.setdefault("_k_sent", {})
        if round not in sent:  # what every node broadcasts in this round (its scalars do not change)
            out = self.outgoing(tick, round)
            sent[round] = (out.sent.copy(), out.scalars.copy())
        d = np.asarray(delivered, dtype=bool) & self.nbr_valid.T[:, None, :]
        self._k_fuse(tick, round, d)
        return sent[round]

    def _k_fusion_arrays(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(the committed state, fresh outputs): x (B, L, n), P, U, L^{-1}, P^{-1} (B, L, n, n) each, views of
        the flat arrays (the outputs become the new state through ``_k_set``)."""
        B, L, n = self.batch, self.L, self.n
        shapes = [(B, L, n)] + [(B, L, n, n)] * 4
        state = self._k_state()
        return (
            [a.reshape(sh) for a, sh in zip(state, shapes)],
            [np.empty_like(a).reshape(sh) for a, sh in zip(state, shapes)],
        )

    def _k_set_fused(self, out: Sequence[np.ndarray]) -> None:
        self._k_set(*(a.reshape((self.batch * self.L,) + a.shape[2:]) for a in out))

    def _k_fuse(self, tick: int, round: int, delivered: np.ndarray) -> None:
        """The compiled fusion of round ``round`` with the delivered mask (K, B, L) of valid, sent slots."""
        raise NotImplementedError


class CompiledIsolatedGroup(CompiledStages, IsolatedGroup):
    """``isolated`` with compiled predict and update."""


class CompiledStateDiffusionGroup(CompiledStages, StateDiffusionGroup):
    """``state_diffusion`` (fixed weights) with compiled predict, update and fusion."""

    def _k_fuse(self, tick: int, round: int, delivered: np.ndarray) -> None:
        from dcukf.blocks.kernels.fusion import fuse_state

        x = np.ascontiguousarray(self._x)
        xo = np.empty_like(x)
        code = np.empty(x.shape[:2], dtype=np.int8)
        fuse_state(self._k_dims, x, self.nbr_idx, delivered, self._k_weights(), self.diverged, xo, code)
        if code.any():
            self._fail(tick, "x_fused", code == 2, "non-finite state")
        self._x = xo


class CompiledInfoDiffusionGroup(CompiledStages, InfoDiffusionGroup):
    """``info_diffusion`` (both means, fixed weights) with compiled predict, update and fusion."""

    def _k_fuse(self, tick: int, round: int, delivered: np.ndarray) -> None:
        from dcukf.blocks.kernels.fusion import fuse_information

        st, out = self._k_fusion_arrays()
        code = np.empty((self.batch, self.L), dtype=np.int8)
        fuse_information(
            self._k_dims,
            *st,
            np.empty_like(st[0]),
            self.nbr_idx,
            delivered,
            self._k_weights(),
            self.diverged,
            self.mean == "information",
            *out,
            code,
        )
        if code.any():
            self._fail(tick, "Omega_fused", code == 1, "fused information matrix not positive definite")
            self._fail(tick, "x_fused", code == 2, "non-finite state")
        self._k_set_fused(out)


class CompiledWACGroup(CompiledStages, WACGroup):
    """``wac_ukf`` (fixed weights) with compiled predict, update and consensus rounds."""

    def _k_fuse(self, tick: int, round: int, delivered: np.ndarray) -> None:
        from dcukf.blocks.kernels.fusion import fuse_moments

        st, out = self._k_fusion_arrays()
        code = np.empty((self.batch, self.L), dtype=np.int8)
        fuse_moments(self._k_dims, *st, self.nbr_idx, delivered, self._k_weights(), self.diverged, *out, code)
        if code.any():
            self._fail(tick, f"x_consensus{round}", code == 2, "non-finite state")
            self._fail(tick, f"P_consensus{round}", code == 1, _CHOL)
        self._k_set_fused(out)


class CompiledCentralizedGroup(CompiledStages, CentralizedGroup):
    """``centralized`` with compiled predict and per-sensor updates (its own sequential order)."""

    update = CentralizedGroup.update  # one sensor at a time, each through the compiled _local_update


#: estimator kind -> its compiled group class
COMPILED: dict[str, type[NodeGroup]] = {
    "isolated": CompiledIsolatedGroup,
    "state_diffusion": CompiledStateDiffusionGroup,
    "info_diffusion": CompiledInfoDiffusionGroup,
    "wac_ukf": CompiledWACGroup,
    "centralized": CompiledCentralizedGroup,
}


def model_unsupported(model) -> str | None:
    """Why the kernels cannot predict with ``model`` (None: they can: a linear model entirely compiled, any
    other model's sigma points propagated by the model in one Python call and the rest compiled)."""
    if int(model.n) > MAX_N:
        return f"state dimension n = {model.n} > {MAX_N} (the compiled kernels are for small matrices)"
    m = int(getattr(model, "m", 1))
    if m > 1 and getattr(model, "comminution", "per_period") != "per_period":
        return f"process model with m = {m} sub-steps in the 'per_substep' reading"
    return None


def sensors_note(sensors: Mapping[str, SensorModel]) -> str:
    """What of the update stays numpy: '' when every sensor is linear (compiled update)."""
    bad = [s for s, sm in sensors.items() if not sm.is_linear]
    return (
        (
            f"the update runs the numpy group's code: sensor '{bad[0]}' is not linear (no C); the compiled "
            f"update is for linear sensors"
        )
        if bad
        else ""
    )


def unsupported(kind: str, model, sensors: Mapping[str, SensorModel], options: Mapping[str, object]) -> str | None:
    """Why estimator ``kind`` with this model, these sensors and options has no compiled kernel (None: it has)."""
    from dcukf.blocks.kernels.jit import unavailable_reason

    if kind not in COMPILED:
        return f"estimator kind '{kind}' has no compiled kernel (compiled: {', '.join(COMPILED)})"
    why = unavailable_reason()
    if why:
        return why
    why = model_unsupported(model)
    if why:
        return why
    fw = options.get("fusion_weights", "fixed")
    if fw not in (None, "fixed"):
        return f"fusion_weights = {fw!r}: the compiled kernel fuses with the fixed weights only"
    return None


def requested_kernel(option: object) -> str:
    """The kernel asked for: the estimator option when given (not None), else ``$DCUKF_KERNEL``, else 'auto'."""
    if option is not None:
        return str(option)
    env = os.environ.get(ENV, "").strip()
    if not env:
        return "auto"
    if env not in KERNELS:
        raise BlockError(f"environment variable {ENV} = {env!r}: valid are {', '.join(repr(k) for k in KERNELS)}")
    return env


def select_kernel(
    kind: str, model, sensors: Mapping[str, SensorModel], options: Mapping[str, object], default: type[NodeGroup]
) -> tuple[type[NodeGroup], str, str]:
    """(group class, 'numpy' | 'compiled', note) for estimator ``kind``: see the module docstring."""
    want = requested_kernel(options.get("kernel"))
    if want == "numpy":
        return default, "numpy", "asked for"
    why = unsupported(kind, model, sensors, options)
    if why is None:
        notes = (
            []
            if type(model) is LinearModel
            else [
                f"process model '{getattr(model, 'name', type(model).__name__)}' ({type(model).__name__}) propagates "
                f"the sigma points in Python, one call per prediction"
            ]
        )
        return COMPILED[kind], "compiled", "; ".join(notes + [n for n in (sensors_note(sensors),) if n])
    if want == "compiled":
        raise BlockError(
            f"estimator '{kind}': kernel = 'compiled' is not available here: {why} (use kernel = 'auto' or 'numpy')"
        )
    return default, "numpy", why


__all__: Sequence[str] = (
    "COMPILED",
    "KERNELS",
    "ENV",
    "MAX_N",
    "CompiledStages",
    "CompiledIsolatedGroup",
    "CompiledStateDiffusionGroup",
    "CompiledInfoDiffusionGroup",
    "CompiledWACGroup",
    "CompiledCentralizedGroup",
    "select_kernel",
    "requested_kernel",
    "unsupported",
)
