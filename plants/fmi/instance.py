"""Open an FMU once and run instances of it: FMI 2.0 and 3.0, Co-Simulation ('cs') and Model Exchange ('me').

``open_fmu(path)`` reads the catalogue once and extracts a .fmu file into a private temporary folder
(``dcukf-fmu-*``) that ``close()`` always removes, also when the extraction or an instantiation fails (an
extracted FMU directory is used in place and left alone). ``FmuFile.instantiate(interface, name)`` gives an
:class:`FmuInstance`; closing the file frees its live instances first.

The life cycle (instantiate, initialize, reset, terminate, free, FMU state) goes through fmpy's FMU classes.
The calls made per step or per sigma point (get/set Real or Float64, doStep, setTime, setContinuousStates,
getDerivatives) go straight to the C functions of the binary fmpy loaded, bound here with their FMI
signatures and called with the addresses of preallocated or the caller's float64 arrays. Every status above
warning (and a NULL instance) raises :class:`~dcukf.plants.errors.FmiCallError` naming the FMU, the instance,
the call, the status and what the FMU logged.

Not thread-safe: one thread drives a file and its instances (a :class:`Refs` buffer is shared by them).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
import weakref
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from dcukf.plants.errors import FmiCallError, PlantError
from dcukf.plants.fmi.catalogue import Catalogue, read_catalogue

INTERFACES = {"cs": "Co-Simulation", "me": "Model Exchange"}
_MAX_EVENT_ITERATIONS = 100
_LOG_LENGTH = 100

_P, _D, _N = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t
# role -> (C function, argument types), return type fmi2Status / fmi3Status (int); pointers are passed as addresses
_CALLS = {
    2: {
        "set": ("fmi2SetReal", (_P, _P, _N, _P)),
        "get": ("fmi2GetReal", (_P, _P, _N, _P)),
        "step": ("fmi2DoStep", (_P, _D, _D, ctypes.c_int)),
        "time": ("fmi2SetTime", (_P, _D)),
        "states": ("fmi2SetContinuousStates", (_P, _P, _N)),
        "der": ("fmi2GetDerivatives", (_P, _P, _N)),
    },
    3: {
        "set": ("fmi3SetFloat64", (_P, _P, _N, _P, _N)),
        "get": ("fmi3GetFloat64", (_P, _P, _N, _P, _N)),
        "step": ("fmi3DoStep", (_P, _D, _D, ctypes.c_bool, _P, _P, _P, _P)),
        "time": ("fmi3SetTime", (_P, _D)),
        "states": ("fmi3SetContinuousStates", (_P, _P, _N)),
        "der": ("fmi3GetContinuousStateDerivatives", (_P, _P, _N)),
    },
}
_ROLES = {"cs": ("set", "get", "step"), "me": ("set", "get", "time", "states", "der")}


class FmuMessage(NamedTuple):
    """One message the FMU logged: FMI status, category and text."""

    status: int
    category: str
    text: str


class Refs:
    """Value references of Real / Float64 variables (``names``, in this order) with a preallocated float64
    buffer ``values`` (n,), for the per-step calls. Made by :meth:`FmuFile.refs`."""

    __slots__ = ("names", "n", "values", "_vrs", "vr_address", "value_address")

    def __init__(self, names: Sequence[str], value_references: Sequence[int]):
        self.names = tuple(names)
        self.n = len(self.names)
        self._vrs = np.array(value_references, dtype=np.uint32).reshape(self.n)
        self.values = np.zeros(self.n)
        self.vr_address = self._vrs.ctypes.data
        self.value_address = self.values.ctypes.data


def _listing(names: Sequence[str], limit: int = 40) -> str:
    shown = ", ".join(names[:limit])
    return (shown + f", ... ({len(names)} in all)") if len(names) > limit else (shown or "(none)")


def _offers(cat: Catalogue) -> str:
    have = [
        label
        for label, iface in (
            ("Co-Simulation", cat.co_simulation),
            ("Model Exchange", cat.model_exchange),
            ("Scheduled Execution", cat.scheduled_execution),
        )
        if iface is not None
    ]
    return " and ".join(have) if have else "no interface"


def _remove_folder(folder: str, owner_pid: int) -> None:
    if os.getpid() == owner_pid:  # a forked child never removes its parent's folder
        shutil.rmtree(folder, ignore_errors=True)


class FmuFile:
    """An opened FMU: its :class:`Catalogue` (``catalogue``), the extracted files (``directory``) and the
    instances made from it. Use as a context manager or call ``close()`` (idempotent)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.catalogue = read_catalogue(self.path)
        self.name = self.catalogue.label
        if self.catalogue.major not in (2, 3):
            raise PlantError(f"FMU '{self.name}': FMI {self.catalogue.fmi_version} is not supported; valid: 2.0, 3.0")
        self._instances: list[FmuInstance] = []
        self._closed = False
        if self.path.is_dir():
            self.directory = self.path
            self._cleanup = None
            return
        folder = tempfile.mkdtemp(prefix="dcukf-fmu-")
        self._cleanup = weakref.finalize(self, _remove_folder, folder, os.getpid())
        self.directory = Path(folder)
        try:
            import fmpy

            fmpy.extract(str(self.path), folder)
        except Exception as exc:  # noqa: BLE001 - a broken archive, a full disk: the folder goes, the error stays
            self._cleanup()
            raise PlantError(f"FMU '{self.name}': cannot extract {self.path}: {type(exc).__name__}: {exc}") from None

    def refs(self, names: Sequence[str], what: str = "variable") -> Refs:
        """Value references of the Real / Float64 variables ``names``; ``what`` names their role in errors."""
        variables = self.catalogue.variables
        names = tuple(names)
        unknown = [n for n in names if n not in variables]
        if unknown:
            raise PlantError(
                f"FMU '{self.name}': {what} {unknown} not found; valid Real/Float64 variables: "
                f"{_listing(self.catalogue.real_names())}"
            )
        other = [f"{n} ({variables[n].type})" for n in names if not variables[n].real]
        if other:
            raise PlantError(
                f"FMU '{self.name}': {what} {other} are not Real/Float64 variables, the only kind "
                f"this layer reads and sets"
            )
        return Refs(names, [variables[n].value_reference for n in names])

    def instantiate(self, interface: str, name: str = "dcukf") -> FmuInstance:
        """A new instance for ``interface`` 'cs' (Co-Simulation) or 'me' (Model Exchange)."""
        if self._closed:
            raise PlantError(f"FMU '{self.name}' is closed; open it again to instantiate")
        return FmuInstance(self, interface, name)

    def close(self) -> None:
        """Free every live instance (terminated first when initialized), then remove the extracted folder."""
        if self._closed:
            return
        self._closed = True
        try:
            for inst in list(self._instances):
                inst.close()
        finally:
            if self._cleanup is not None:
                self._cleanup()

    def __enter__(self) -> FmuFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_fmu(path: str | os.PathLike) -> FmuFile:
    """Open the FMU at ``path`` (a .fmu file or an extracted directory); see :class:`FmuFile`."""
    return FmuFile(path)


class FmuInstance:
    """One instance of an FMU (FMI 2.0 or 3.0) for Co-Simulation or Model Exchange.

    ``log`` holds the last messages the FMU logged (:class:`FmuMessage`). ``close()`` (idempotent) terminates
    an initialized instance and frees it; a closed instance refuses every call.
    """

    def __init__(self, file: FmuFile, interface: str, name: str):
        import fmpy
        from fmpy.fmi2 import FMU2Model, FMU2Slave
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        cat = file.catalogue
        if interface not in INTERFACES:
            raise PlantError(f"FMU '{file.name}': interface {interface!r} is not known; valid: 'cs', 'me'")
        iface = cat.co_simulation if interface == "cs" else cat.model_exchange
        if iface is None:
            raise PlantError(f"FMU '{file.name}' has no {INTERFACES[interface]} interface; it offers {_offers(cat)}")
        self.file, self.interface, self.name = file, interface, name
        self.fmi_version = cat.major
        self.n_states = cat.n_continuous_states
        self.log: deque[FmuMessage] = deque(maxlen=_LOG_LENGTH)
        self._logged = self._reported = 0
        self._v3 = self.fmi_version == 3
        folder = fmpy.platform_tuple if self._v3 else fmpy.platform
        library = Path("binaries", folder, iface.model_identifier + fmpy.sharedLibraryExtension)
        if not (file.directory / library).is_file():
            raise PlantError(
                f"FMU '{file.name}' has no binary for this platform ({folder}): {library} is missing; "
                f"it has: {', '.join(cat.platforms) or 'no binaries'}"
            )
        cls = {(2, "cs"): FMU2Slave, (2, "me"): FMU2Model, (3, "cs"): FMU3Slave, (3, "me"): FMU3Model}
        cwd = os.getcwd()  # fmpy changes into the binary's folder while loading and not back when loading fails
        try:
            self._fmu = cls[(self.fmi_version, interface)](
                guid=cat.token,
                unzipDirectory=str(file.directory),
                modelIdentifier=iface.model_identifier,
                instanceName=name,
            )
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exceptions for a library that does not load
            raise PlantError(f"FMU '{file.name}': cannot load {library}: {exc}") from None
        finally:
            os.chdir(cwd)
        self._initialized = self._used = self._closed = False
        self._inputs_set: tuple[Refs, np.ndarray] | None = None
        if self._v3:
            self._flags = (ctypes.c_bool * 3)()  # eventHandlingNeeded, terminateSimulation, earlyReturn
            self._last_time = ctypes.c_double()
            self._flag_addresses = tuple(
                ctypes.addressof(self._flags) + i * ctypes.sizeof(ctypes.c_bool) for i in range(3)
            ) + (ctypes.addressof(self._last_time),)
        self._instantiate()
        self._c = self._fmu.component
        file._instances.append(self)  # from here on, closing the file frees this instance
        self._bind()

    # ------------------------------------------------------------------------------------------ internals
    def _on_message(self, status: int, category: bytes | None, message: bytes | None) -> None:
        text = (message or b"").decode("utf-8", "replace")
        if not self._v3:
            text = text.replace("%%", "%")  # FMI 2 messages are printf formats; arguments are not expanded here
        self.log.append(FmuMessage(int(status), (category or b"").decode("utf-8", "replace"), text))
        self._logged += 1

    def _failed(self, call: str, status: int | None, detail: str = "") -> FmiCallError:
        new = min(self._logged - self._reported, len(self.log))
        self._reported = self._logged
        messages = [m.text for m in list(self.log)[len(self.log) - new :]] if new else []
        return FmiCallError(self.file.name, self.name, call, status, messages, detail)

    def _instantiate(self) -> None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        if self._v3:

            def log_message(env, status, category, message):
                self._on_message(status, category, message)

            kwargs = {"logMessage": log_message}
            call = "fmi3InstantiateCoSimulation" if self.interface == "cs" else "fmi3InstantiateModelExchange"
        else:

            def logger(env, instance, status, category, message):
                self._on_message(status, category, message)

            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(logger)
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            kwargs = {"callbacks": callbacks}  # fmpy keeps it referenced for the instance's lifetime
            call = "fmi2Instantiate"
        try:
            self._fmu.instantiate(**kwargs)
        except Exception:  # noqa: BLE001 - fmpy raises a bare Exception when the FMU returns NULL
            if self._fmu.component:
                raise
            self._fmu.freeLibrary()  # no instance exists; release this object's library handle only
            raise self._failed(call, None) from None

    def _bind(self) -> None:
        """Bind the per-step C functions of this interface; the other interface's calls refuse clearly."""
        own = _ROLES[self.interface]
        self._names = {role: spec[0] for role, spec in _CALLS[self.fmi_version].items()}
        for role, (cname, argtypes) in _CALLS[self.fmi_version].items():
            if role in own:
                fn = ctypes.CFUNCTYPE(ctypes.c_int, *argtypes)((cname, self._fmu.dll))
            else:
                fn = self._refusal(f"{cname} is not a {INTERFACES[self.interface]} call")
            setattr(self, f"_{role}", fn)

    def _refusal(self, why: str):
        def refuse(*_args):
            raise PlantError(f"FMU '{self.file.name}', instance '{self.name}': {why}")

        return refuse

    def _fmpy(self, method: str, *args, **kwargs):
        """Call one of fmpy's FMU methods; its FMICallException becomes an FmiCallError."""
        from fmpy.fmi1 import FMICallException

        if self._closed:
            self._refusal("the instance is closed")()
        try:
            return getattr(self._fmu, method)(*args, **kwargs)
        except FMICallException as exc:
            raise self._failed(exc.function, exc.status) from None

    # ------------------------------------------------------------------------------------------ life cycle
    def initialize(self, start_time: float = 0.0, start: Mapping[str, float] | None = None) -> FmuInstance:
        """Set ``start`` values (name -> value), run the initialization at ``start_time`` [s] and, for Model
        Exchange, the event iteration, then enter continuous-time mode. An instance initialized before (or
        whose initialization failed) is reset first. Returns the instance."""
        if self._used:
            self._fmpy("reset")
        self._used = True
        self._initialized = False
        self._inputs_set = None
        if not self._v3:
            self._fmpy("setupExperiment", startTime=start_time)
        if start:
            self.set(start)
        if self._v3:
            self._fmpy("enterInitializationMode", startTime=start_time)
        else:
            self._fmpy("enterInitializationMode")
        self._fmpy("exitInitializationMode")
        self._initialized = True
        if self.interface == "me":
            update, call = (
                ("updateDiscreteStates", "fmi3UpdateDiscreteStates")
                if self._v3
                else ("newDiscreteStates", "fmi2NewDiscreteStates")
            )
            for _ in range(_MAX_EVENT_ITERATIONS):
                needed, terminate = self._fmpy(update)[:2]
                if terminate:
                    raise self._failed(
                        call, 0, "but asked to terminate the simulation during the initial event iteration"
                    )
                if not needed:
                    break
            else:
                raise PlantError(
                    f"FMU '{self.file.name}', instance '{self.name}': the initial event iteration did "
                    f"not converge in {_MAX_EVENT_ITERATIONS} iterations"
                )
            self._fmpy("enterContinuousTimeMode")
        return self

    def close(self) -> None:
        """Terminate (when initialized; a refusal is ignored) and free the instance; idempotent."""
        if self._closed:
            return
        self._closed = True
        for role in _CALLS[self.fmi_version]:
            setattr(self, f"_{role}", self._refusal("the instance is closed"))
        try:
            if self._initialized:
                try:
                    self._fmu.terminate()
                except Exception:  # noqa: BLE001 - an instance that failed may refuse to terminate; free it anyway
                    pass
        finally:
            self._fmu.freeInstance()  # fmpy also unloads this object's library handle here
            if self in self.file._instances:
                self.file._instances.remove(self)

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------ values
    def set_reals(self, refs: Refs, values) -> None:
        """Set the variables of ``refs`` to ``values`` (refs.n,) float64."""
        n = refs.n
        if n == 0:
            return
        refs.values[:] = values
        self._inputs_set = None
        if self._v3:
            status = self._set(self._c, refs.vr_address, n, refs.value_address, n)
        else:
            status = self._set(self._c, refs.vr_address, n, refs.value_address)
        if status > 1:
            raise self._failed(self._names["set"], status, f"setting {list(refs.names)}")

    def get_reals(self, refs: Refs, out: np.ndarray | None = None) -> np.ndarray:
        """The values of the variables of ``refs`` (refs.n,) float64, written into ``out`` when given."""
        n = refs.n
        if n:
            if self._v3:
                status = self._get(self._c, refs.vr_address, n, refs.value_address, n)
            else:
                status = self._get(self._c, refs.vr_address, n, refs.value_address)
            if status > 1:
                raise self._failed(self._names["get"], status, f"reading {list(refs.names)}")
        if out is None:
            return refs.values.copy()
        out[...] = refs.values
        return out

    def set(self, values: Mapping[str, float]) -> None:
        """Set Real / Float64 variables by name (not for per-step use: it builds the value references)."""
        self.set_reals(self.file.refs(list(values)), np.array(list(values.values()), dtype=np.float64))

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Real / Float64 variables by name -> (len(names),) float64 (not for per-step use)."""
        return self.get_reals(self.file.refs(names))

    # ------------------------------------------------------------------------------------------ Co-Simulation
    def do_step(self, t: float, h: float) -> None:
        """Advance from the communication point ``t`` [s] over ``h`` [s]; a step that stops early (FMI 3.0
        terminateSimulation or early return) is an error."""
        if self._v3:
            status = self._step(self._c, t, h, True, *self._flag_addresses)
            if status <= 1 and (self._flags[1] or self._flags[2]):
                why = "terminateSimulation" if self._flags[1] else "an early return"
                raise self._failed(
                    "fmi3DoStep", status, f"with {why} at t = {self._last_time.value!r} (from t = {t!r} over {h!r} s)"
                )
        else:
            status = self._step(self._c, t, h, 1)
        if status > 1:
            raise self._failed(self._names["step"], status, f"from t = {t!r} over {h!r} s")

    # ------------------------------------------------------------------------------------------ Model Exchange
    def set_time(self, t: float) -> None:
        """Set the model time [s] (Model Exchange)."""
        status = self._time(self._c, t)
        if status > 1:
            raise self._failed(self._names["time"], status, f"at t = {t!r}")

    def derivatives(self, X, U=None, *, inputs: Refs | None = None) -> np.ndarray:
        """dx/dt at continuous states X (..., n) in the FMU's state order -> (..., n) (Model Exchange).

        U: values of the variables ``inputs`` at each point, broadcastable to (..., inputs.n), or None to keep
        the inputs' current values; they are set only where they change from one point to the next."""
        return self._sweep(X, U, inputs, None)

    def outputs(self, X, refs: Refs, U=None, *, inputs: Refs | None = None) -> np.ndarray:
        """The variables of ``refs`` at continuous states X (..., n) -> (..., refs.n) (Model Exchange); U and
        ``inputs`` as in :meth:`derivatives`."""
        return self._sweep(X, U, inputs, refs)

    def _sweep(self, X, U, inputs: Refs | None, read: Refs | None) -> np.ndarray:
        n = self.n_states
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim == 0 or X.shape[-1] != n:
            raise PlantError(
                f"FMU '{self.file.name}': states have shape {X.shape}; this FMU has n = {n} "
                f"continuous states (..., {n})"
            )
        lead = X.shape[:-1]
        Xf = X.reshape(int(np.prod(lead, dtype=np.int64)), n)  # not -1: a component without states has n = 0
        points = Xf.shape[0]
        p = n if read is None else read.n
        out = np.empty((points, p))
        Uf = changed = None
        if U is not None:
            if inputs is None:
                raise PlantError(f"FMU '{self.file.name}': input values U were given without their Refs (inputs)")
            try:
                Uf = np.ascontiguousarray(np.broadcast_to(np.asarray(U, dtype=np.float64), lead + (inputs.n,)))
            except ValueError:
                raise PlantError(
                    f"FMU '{self.file.name}': inputs have shape {np.shape(U)}, which does not "
                    f"broadcast to {lead + (inputs.n,)}"
                ) from None
            Uf = Uf.reshape(points, inputs.n)
            if inputs.n and points:
                changed = np.empty(points, dtype=bool)
                changed[1:] = np.any(Uf[1:] != Uf[:-1], axis=1)
                last = self._inputs_set
                changed[0] = last is None or last[0] is not inputs or not np.array_equal(last[1], Uf[0])
        c, v3 = self._c, self._v3
        set_states, set_inputs = self._states, self._set
        fetch = self._der if read is None else self._get
        x_at, out_at, sx, so = Xf.ctypes.data, out.ctypes.data, 8 * n, 8 * p
        if changed is not None:
            u_at, su, nu, u_vrs = Uf.ctypes.data, 8 * inputs.n, inputs.n, inputs.vr_address
        for i in range(points):
            if changed is not None and changed[i]:
                status = set_inputs(c, u_vrs, nu, u_at + su * i, nu) if v3 else set_inputs(c, u_vrs, nu, u_at + su * i)
                if status > 1:
                    raise self._failed(self._names["set"], status, f"setting the inputs {list(inputs.names)}")
            status = set_states(c, x_at + sx * i, n)
            if status > 1:
                raise self._failed(self._names["states"], status, f"at x = {Xf[i].tolist()}")
            if read is None:
                status = fetch(c, out_at + so * i, n)
            elif v3:
                status = fetch(c, read.vr_address, p, out_at + so * i, p)
            else:
                status = fetch(c, read.vr_address, p, out_at + so * i)
            if status > 1:
                call = self._names["der" if read is None else "get"]
                raise self._failed(call, status, f"at x = {Xf[i].tolist()}")
        if changed is not None:
            self._inputs_set = (inputs, Uf[-1].copy())
        return out.reshape(lead + (p,))

    # ------------------------------------------------------------------------------------------ FMU state
    def get_state(self):
        """A copy of the FMU's internal state (an opaque handle; free it with :meth:`free_state`)."""
        return self._fmpy("getFMUState" if self._v3 else "getFMUstate")

    def set_state(self, state) -> None:
        """Restore a state from :meth:`get_state` or :meth:`deserialize_state`."""
        self._inputs_set = None  # the restored state carries its own input values
        self._fmpy("setFMUState" if self._v3 else "setFMUstate", state)

    def free_state(self, state) -> None:
        """Free a state handle."""
        self._fmpy("freeFMUState" if self._v3 else "freeFMUstate", state)

    def serialize_state(self, state) -> bytes:
        """The state as bytes (restorable in another instance of the same FMU)."""
        return self._fmpy("serializeFMUState" if self._v3 else "serializeFMUstate", state)

    def deserialize_state(self, data: bytes):
        """A state handle from bytes made by :meth:`serialize_state`."""
        return self._fmpy("deserializeFMUState" if self._v3 else "deSerializeFMUstate", data)
