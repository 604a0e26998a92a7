"""Build the built-in plants into FMI 2.0 / FMI 3.0 FMUs (Co-Simulation and Model Exchange in one binary).

Each FMU is compiled with one direct C compiler call (``cc -shared -fPIC``) from three parts:

- the plant's equations, ``plants/<name>/*.c`` (``model.c``), and the C files its spec generates from data
  (``PlantSpec.generated_sources``: the power grid's case table);
- the shared FMI glue, ``plants/glue/`` (``glue_core.c`` plus ``glue_fmi2.c`` or ``glue_fmi3.c``);
- ``plant_config.h`` and ``modelDescription.xml``, generated here from the plant's
  :class:`plants.spec.PlantSpec` (the twin's ``SPEC`` is the one source of truth for names, units, descriptions
  and default values), with the FMI headers that ship with fmpy (``fmpy/c-code``).

FMUs land in a cache directory (:func:`default_cache_dir`: ``$DCUKF_FMU_CACHE`` if set, else ``fmus/`` of the
checkout when dcukf runs from its repository, else the per-user cache folder of ``platformdirs``) under a file
name that carries a hash of every input, so a changed source rebuilds and an unchanged one does not. Builds are
atomic (a temporary file renamed into place), so concurrent builds of the same FMU are safe; the file is
created with the user's umask like any other file. Each FMU carries
its C sources in ``sources/`` (listed in ``modelDescription.xml`` for FMI 2.0, in
``sources/buildDescription.xml`` for FMI 3.0), so any machine can rebuild its binary.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import secrets
import shutil
import subprocess
import sys
import tempfile
import tomllib
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from dcukf.plants.errors import PlantError
from dcukf.plants.registry import builtin_plants, get_plant
from dcukf.plants.spec import PlantSpec

BUILD_FORMAT = "dcukf-fmu-1"  # bump when the generated files or the FMU layout change
GLUE_DIR = Path(__file__).parent / "glue"
FMI_VERSIONS = (2, 3)
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-fvisibility=hidden")
LIBS = ("-lm",)
DEFAULT_MAX_STEP = 0.01  # s: default maximum internal RK4 step of Co-Simulation doStep
# (stop time, communication step) of each built-in plant's DefaultExperiment, from docs/benchmarks.md
DEFAULT_EXPERIMENT: Mapping[str, tuple[float, float]] = {
    "wac": (10.0, 0.1),
    "three_inertia": (60.0, 0.05),
    "power_grid_14": (10.0, 0.02),
    "power_grid_39": (10.0, 0.02),
    "power_grid_npcc": (10.0, 0.02),
}
_FALLBACK_EXPERIMENT = (10.0, 0.1)
_CACHE_ENV = "DCUKF_FMU_CACHE"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)  # fixed member timestamps: identical inputs give identical archives


class PlantBuildWarning(UserWarning):
    """The C compiler printed warnings while building an FMU."""


# ---------------------------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class FmuVariable:
    """One Real/Float64 variable of a built-in FMU (identical in the FMI 2.0 and 3.0 builds)."""

    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str
    description: str
    derivative_of: int | None = None  # value reference of the state (for der(x) variables)


def fmu_variables(spec: PlantSpec) -> list[FmuVariable]:
    """The FMU variables of ``spec`` in value-reference order (the layout of ``plants/glue/glue.h``).

    time | states | parameters | max_step | inputs u | noise w1..wn | sensor outputs | der(states).
    """
    _check_names(spec)
    out: list[FmuVariable] = [FmuVariable("time", 0, "independent", "continuous", None, None, "s", "simulation time")]

    def add(name, causality, variability, initial, start, unit, description, derivative_of=None):
        out.append(
            FmuVariable(name, len(out), causality, variability, initial, start, unit, description, derivative_of)
        )

    for s in spec.states:
        add(
            s.name,
            "output",
            "continuous",
            "exact",
            float(s.default),
            s.unit,
            f"state: {s.description} (start value settable before initialization)",
        )
    for p in spec.params:
        add(p.name, "parameter", "tunable", "exact", float(p.default), p.unit, p.description)
    add(
        "max_step",
        "parameter",
        "tunable",
        "exact",
        DEFAULT_MAX_STEP,
        "s",
        "maximum internal RK4 step of Co-Simulation doStep",
    )
    for u in spec.inputs:
        add(u.name, "input", "continuous", None, float(u.default), u.unit, u.description)
    for s, w in zip(spec.states, spec.noise_names):
        add(w, "input", "continuous", None, 0.0, _derivative_unit(s.unit), f"process noise added to d{s.name}/dt")
    for c in spec.channels:
        add(c.name, "output", "continuous", "calculated", None, c.unit, f"sensor: {c.description}")
    for i, s in enumerate(spec.states):
        add(
            f"der({s.name})",
            "local",
            "continuous",
            "calculated",
            None,
            _derivative_unit(s.unit),
            f"d{s.name}/dt",
            derivative_of=1 + i,
        )
    return out


def _check_names(spec: PlantSpec) -> None:
    names = (
        [v.name for v in (*spec.states, *spec.params, *spec.inputs)] + list(spec.noise_names) + list(spec.channel_names)
    )
    reserved = {"time", "max_step"}
    seen: set[str] = set()
    for nm in names:
        if not _IDENT.match(nm):
            raise PlantError(
                f"plant '{spec.name}': variable name '{nm}' is not a C identifier "
                "(letters, digits, '_', not starting with a digit)"
            )
        if nm in reserved:
            raise PlantError(
                f"plant '{spec.name}': variable name '{nm}' is reserved by the FMU glue "
                f"(reserved: {', '.join(sorted(reserved))})"
            )
        if nm in seen:
            raise PlantError(f"plant '{spec.name}': variable name '{nm}' is used twice")
        seen.add(nm)
    if not _IDENT.match(spec.name):
        raise PlantError(f"plant name '{spec.name}' is not a C identifier; it is the FMU's modelIdentifier")


# ---------------------------------------------------------------------------------------------- units

_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED_UNITS = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Hz": {"s": -1},
}


def _unit_exponents(unit: str) -> dict[str, int] | None:
    """SI base-unit exponents of a unit string like 'N.m.s/rad' or '1/s2'; None if not understood."""
    if not unit:
        return None
    num, _, den = unit.partition("/")
    if "/" in den:
        return None
    exps: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        for tok in part.split("."):
            if tok in ("", "1"):
                continue
            m = re.fullmatch(r"([A-Za-z]+)(-?\d+)?", tok)
            if not m:
                return None
            sym, power = m.group(1), int(m.group(2) or 1)
            base = {sym: 1} if sym in _BASE_UNITS else _DERIVED_UNITS.get(sym)
            if base is None:
                return None
            for k, v in base.items():
                exps[k] = exps.get(k, 0) + sign * power * v
    return {k: v for k, v in exps.items() if v}


def _unit_name(exps: Mapping[str, int]) -> str:
    def fmt(k: str, v: int) -> str:
        return k if v == 1 else f"{k}{v}"

    num = [fmt(k, exps[k]) for k in _BASE_UNITS if exps.get(k, 0) > 0]
    den = [fmt(k, -exps[k]) for k in _BASE_UNITS if exps.get(k, 0) < 0]
    name = ".".join(num) or "1"
    return name + ("/" + ".".join(den) if den else "")


def _derivative_unit(unit: str) -> str:
    """Unit of d/dt of a quantity in ``unit`` ('rad' -> 'rad/s', 'rad/s' -> 'rad/s2'); '' if unknown."""
    exps = {} if unit == "" else _unit_exponents(unit)
    if exps is None:
        return ""
    exps = dict(exps)
    exps["s"] = exps.get("s", 0) - 1
    return _unit_name({k: v for k, v in exps.items() if v})


def _unit_definitions(parent: ET.Element, variables: Iterable[FmuVariable]) -> None:
    units = sorted({v.unit for v in variables if v.unit})
    if not units:
        return
    defs = ET.SubElement(parent, "UnitDefinitions")
    for u in units:
        el = ET.SubElement(defs, "Unit", name=u)
        exps = _unit_exponents(u)
        if exps:
            ET.SubElement(el, "BaseUnit", {k: str(exps[k]) for k in _BASE_UNITS if k in exps})


# ---------------------------------------------------------------------------------------------- generated files


def _fmt(x: float) -> str:
    return repr(float(x))


def _config_header(spec: PlantSpec, token: str) -> str:
    variables = fmu_variables(spec)
    n, n_p, n_u, n_y = spec.n, len(spec.params), len(spec.inputs), len(spec.channels)
    vr_x, vr_p = 1, 1 + n
    vr_max = vr_p + n_p
    vr_u = vr_max + 1
    vr_w = vr_u + n_u
    vr_y = vr_w + n
    vr_dx = vr_y + n_y
    assert vr_dx + n == len(variables)
    lines = [
        f"/* Generated by plants/build.py from the PlantSpec of '{spec.name}' ({BUILD_FORMAT}). Do not edit. */",
        "#ifndef PLANT_CONFIG_H",
        "#define PLANT_CONFIG_H",
        "",
        f'#define MODEL_IDENTIFIER "{spec.name}"',
        f'#define INSTANTIATION_TOKEN "{token}"',
        "",
        f"#define NX {n}",
        f"#define NP {n_p}",
        f"#define NU {n_u}",
        f"#define NY {n_y}",
        "",
        "/* value references */",
        "#define VR_TIME 0",
        f"#define VR_X {vr_x}",
        f"#define VR_P {vr_p}",
        f"#define VR_MAX_STEP {vr_max}",
        f"#define VR_U {vr_u}",
        f"#define VR_W {vr_w}",
        f"#define VR_Y {vr_y}",
        f"#define VR_DX {vr_dx}",
        f"#define VR_COUNT {len(variables)}",
        "",
        "/* indices by name */",
    ]
    for prefix, names in (
        ("X", spec.state_names),
        ("P", [p.name for p in spec.params]),
        ("U", [u.name for u in spec.inputs]),
        ("Y", spec.channel_names),
    ):
        lines += [f"#define {prefix}_{nm} {i}" for i, nm in enumerate(names)]
    lines += [
        "",
        "/* default values */",
        # a plant without states still initializes its array of 1 (NX_ALLOC in glue.h)
        "#define X_START_VALUES {" + (", ".join(_fmt(s.default) for s in spec.states) or "0.0") + "}",
        "#define P_DEFAULT_VALUES {" + ", ".join(_fmt(p.default) for p in spec.params) + "}",
        f"#define MAX_STEP_DEFAULT {_fmt(DEFAULT_MAX_STEP)}",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _model_description(spec: PlantSpec, fmi_version: int, token: str, c_files: list[str]) -> bytes:
    variables = fmu_variables(spec)
    stop, step = DEFAULT_EXPERIMENT.get(spec.name, _FALLBACK_EXPERIMENT)
    common = dict(
        modelName=spec.name,
        description=spec.description or spec.name,
        generationTool=f"dcukf plants.build ({BUILD_FORMAT})",
        variableNamingConvention="flat",
    )
    states = [v for v in variables if 1 <= v.vr <= spec.n]
    outputs = [v for v in variables if v.causality == "output"]
    derivatives = [v for v in variables if v.derivative_of is not None]
    initial_unknowns = [v for v in variables if v.causality in ("output", "local") and v.initial == "calculated"]
    if fmi_version == 2:
        root = ET.Element("fmiModelDescription", fmiVersion="2.0", guid=token, numberOfEventIndicators="0", **common)
        flags = dict(
            canGetAndSetFMUstate="true", canSerializeFMUstate="true", canNotUseMemoryManagementFunctions="true"
        )
        me = ET.SubElement(
            root, "ModelExchange", modelIdentifier=spec.name, completedIntegratorStepNotNeeded="true", **flags
        )
        cs = ET.SubElement(
            root, "CoSimulation", modelIdentifier=spec.name, canHandleVariableCommunicationStepSize="true", **flags
        )
        for iface in (me, cs):
            files = ET.SubElement(iface, "SourceFiles")
            for f in c_files:
                ET.SubElement(files, "File", name=f)
    else:
        root = ET.Element("fmiModelDescription", fmiVersion="3.0", instantiationToken=token, **common)
        flags = dict(canGetAndSetFMUState="true", canSerializeFMUState="true")
        ET.SubElement(root, "ModelExchange", modelIdentifier=spec.name, **flags)
        ET.SubElement(
            root, "CoSimulation", modelIdentifier=spec.name, canHandleVariableCommunicationStepSize="true", **flags
        )
    _unit_definitions(root, variables)
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logStatusError", description="errors (always reported)")
    ET.SubElement(cats, "Category", name="logAll", description="debug messages (with logging on)")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=_fmt(stop), stepSize=_fmt(step))

    mv = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attrs = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial is not None:
            attrs["initial"] = v.initial
        typed: dict[str, str] = {}
        if v.unit:
            typed["unit"] = v.unit
        if v.start is not None:
            typed["start"] = _fmt(v.start)
        if v.derivative_of is not None:
            # FMI 2.0: 1-based index into ModelVariables (= vr + 1 here); FMI 3.0: the state's value reference
            typed["derivative"] = str(v.derivative_of + 1 if fmi_version == 2 else v.derivative_of)
        if fmi_version == 2:
            sv = ET.SubElement(mv, "ScalarVariable", attrs)
            ET.SubElement(sv, "Real", typed)
        else:
            ET.SubElement(mv, "Float64", {**attrs, **typed})

    ms = ET.SubElement(root, "ModelStructure")
    state_deps = " ".join(str(s.vr + 1 if fmi_version == 2 else s.vr) for s in states)
    if spec.feedthrough:  # the sensor outputs depend on the states and directly on the inputs u
        inputs_u = [v for v in variables if v.causality == "input" and v.name in {u.name for u in spec.inputs}]
        state_deps = " ".join([*state_deps.split(), *(str(v.vr + 1 if fmi_version == 2 else v.vr) for v in inputs_u)])
    if fmi_version == 2:
        # indices are 1-based positions in ModelVariables: index = vr + 1
        outs = ET.SubElement(ms, "Outputs")
        for v in outputs:  # states depend on themselves, sensors on the states (and the inputs if feedthrough)
            ET.SubElement(
                outs, "Unknown", index=str(v.vr + 1), dependencies=str(v.vr + 1) if v in states else state_deps
            )
        ders = ET.SubElement(ms, "Derivatives")
        for v in derivatives:
            ET.SubElement(ders, "Unknown", index=str(v.vr + 1))
        inits = ET.SubElement(ms, "InitialUnknowns")
        for v in initial_unknowns:
            ET.SubElement(inits, "Unknown", index=str(v.vr + 1))
    else:
        for v in outputs:
            ET.SubElement(ms, "Output", valueReference=str(v.vr), dependencies=str(v.vr) if v in states else state_deps)
        for v in derivatives:
            ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(v.vr))
        for v in initial_unknowns:
            ET.SubElement(ms, "InitialUnknown", valueReference=str(v.vr))
    return _xml_bytes(root)


def _build_description(spec: PlantSpec, c_files: list[str]) -> bytes:
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(
        root,
        "BuildConfiguration",
        modelIdentifier=spec.name,
        description="compile every source file into one shared library; link the C math library",
    )
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for f in c_files:
        ET.SubElement(sfs, "SourceFile", name=f)
    ET.SubElement(sfs, "IncludeDirectory", name=".")
    ET.SubElement(bc, "Library", name="m", description="C math library (libm)")
    return _xml_bytes(root)


# ---------------------------------------------------------------------------------------------- inputs and hash


def _fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _source_files(spec: PlantSpec, fmi_version: int) -> dict[str, bytes]:
    """File name -> content of every hand-written source that goes into ``sources/``."""
    if fmi_version not in FMI_VERSIONS:
        raise PlantError(f"fmi_version {fmi_version!r} is not supported; valid: 2, 3")
    files: dict[str, bytes] = {}

    def add(path: Path) -> None:
        if path.name in files:
            raise PlantError(
                f"plant '{spec.name}': source file name '{path.name}' ({path}) clashes with another "
                "source of the FMU (glue, FMI headers or generated files)"
            )
        try:
            files[path.name] = path.read_bytes()
        except OSError as e:
            raise PlantError(f"cannot read FMU source '{path}': {e}") from e

    for nm in ("glue.h", "glue_core.c", f"glue_fmi{fmi_version}.c"):
        add(GLUE_DIR / nm)
    headers = _fmi_header_dir()
    for nm in (
        f"fmi{fmi_version}Functions.h",
        f"fmi{fmi_version}FunctionTypes.h",
        "fmi2TypesPlatform.h" if fmi_version == 2 else "fmi3PlatformTypes.h",
    ):
        add(headers / nm)
    src = Path(spec.source_dir)
    model_files = sorted(p for p in src.glob("*") if p.suffix in (".c", ".h") and p.is_file())
    if not any(p.suffix == ".c" for p in model_files):
        raise PlantError(
            f"plant '{spec.name}': no C equations (*.c) in its source_dir '{src}'; expected model.c "
            "defining model_derivatives, model_outputs and model_check_parameters (see plants/glue/glue.h)"
        )
    generated_names = ("plant_config.h", "modelDescription.xml", "buildDescription.xml")
    for p in model_files:
        if p.name in generated_names:
            raise PlantError(f"plant '{spec.name}': '{p}' has the name of a generated file; rename it")
        add(p)
    for nm, text in (spec.generated_sources() if spec.generated_sources is not None else {}).items():
        if nm in files or nm in generated_names or Path(nm).name != nm or Path(nm).suffix not in (".c", ".h"):
            raise PlantError(
                f"plant '{spec.name}': generated source '{nm}' must be a new *.c or *.h file name "
                f"(no folder), not one of {sorted([*files, *generated_names])}"
            )
        files[nm] = text.encode("utf-8")
    return files


def _spec_fingerprint(spec: PlantSpec) -> str:
    data = {
        "name": spec.name,
        "description": spec.description,
        "variables": [vars(v) for v in fmu_variables(spec)],
        "experiment": DEFAULT_EXPERIMENT.get(spec.name, _FALLBACK_EXPERIMENT),
    }
    if spec.feedthrough:  # only then: the FMUs of the plants without feed-through keep their hashes
        data["feedthrough"] = True
    return json.dumps(data, sort_keys=True)


def source_hash(spec: PlantSpec, fmi_version: int = 2) -> str:
    """SHA-256 (hex) of every input of the FMU build: sources, headers, spec-derived data, flags, format."""
    h = hashlib.sha256()
    for part in (
        BUILD_FORMAT,
        str(fmi_version),
        " ".join(CFLAGS + LIBS),
        _platform_folder(fmi_version),
        _spec_fingerprint(spec),
    ):
        h.update(part.encode() + b"\0")
    for nm, content in sorted(_source_files(spec, fmi_version).items()):
        h.update(nm.encode() + b"\0" + str(len(content)).encode() + b"\0" + content)
    return h.hexdigest()


def _token(digest: str) -> str:
    d = digest[:32]
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


# ---------------------------------------------------------------------------------------------- platform


def _platform_folder(fmi_version: int) -> str:
    """The FMU's binaries/ sub-folder for this machine (the one fmpy loads)."""
    machine = platform.machine().lower()
    arch = {"x86_64": "x86_64", "amd64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64"}.get(machine)
    if sys.platform.startswith("linux"):
        system, fmi2_name = "linux", "linux64"
    elif sys.platform == "darwin":
        system, fmi2_name = "darwin", "darwin64"
    else:
        raise PlantError(f"building FMUs is supported on Linux and macOS only, not on '{sys.platform}'")
    if arch is None or sys.maxsize <= 2**32:
        raise PlantError(f"building FMUs needs a 64-bit x86_64 or aarch64 machine, this is '{platform.machine()}'")
    return fmi2_name if fmi_version == 2 else f"{arch}-{system}"


def _shared_library_suffix() -> str:
    return ".dylib" if sys.platform == "darwin" else ".so"


def find_compiler() -> str:
    """Path of the C compiler: ``$CC`` if set, else ``gcc``, else ``cc``; a clear PlantError if none exists."""
    cc = os.environ.get("CC")
    if cc:
        found = shutil.which(cc)
        if not found:
            raise PlantError(
                f"the C compiler named by the environment variable CC='{cc}' was not found; set CC to "
                "an installed compiler or unset it to use gcc (install it with `apt-get install gcc` "
                "on Debian/Ubuntu, `xcode-select --install` on macOS)"
            )
        return found
    for name in ("gcc", "cc"):
        found = shutil.which(name)
        if found:
            return found
    raise PlantError(
        "no C compiler found (looked for $CC, gcc and cc on PATH); building the plant FMUs needs one: "
        "install it with `apt-get install gcc` (Debian/Ubuntu), `dnf install gcc` (Fedora) or "
        "`xcode-select --install` (macOS)"
    )


# ---------------------------------------------------------------------------------------------- build


@lru_cache(maxsize=1)
def checkout_root() -> Path | None:
    """The repository checkout this dcukf runs from (an editable install or the source tree), or None when it
    is installed (a wheel in site-packages): :func:`is_checkout` of the folder holding ``plants/``."""
    root = Path(__file__).resolve().parent.parent
    return root if is_checkout(root) else None


def is_checkout(folder: Path) -> bool:
    """Whether ``folder`` is a dcukf repository: its ``pyproject.toml`` names the project ``dcukf`` and maps the
    package ``dcukf`` to the folder itself (``package-dir = {"dcukf" = "."}``)."""
    try:
        data = tomllib.loads((Path(folder) / "pyproject.toml").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    project = data.get("project")
    tool = data.get("tool")
    setuptools = tool.get("setuptools") if isinstance(tool, dict) else None
    package_dir = setuptools.get("package-dir") if isinstance(setuptools, dict) else None
    return (
        isinstance(project, dict)
        and project.get("name") == "dcukf"
        and isinstance(package_dir, dict)
        and package_dir.get("dcukf") == "."
    )


def user_cache_dir() -> Path:
    """The per-user FMU cache of an installed dcukf (``platformdirs.user_cache_dir("dcukf")``, e.g.
    ``~/.cache/dcukf`` on Linux, honouring ``$XDG_CACHE_HOME``)."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("dcukf", appauthor=False))


def default_cache_dir() -> Path:
    """Where built FMUs are cached: ``$DCUKF_FMU_CACHE`` if set; else ``fmus/`` of the checkout when dcukf runs
    from its repository (:func:`checkout_root`); else the per-user cache folder (:func:`user_cache_dir`)."""
    env = os.environ.get(_CACHE_ENV)
    if env:
        return Path(env)
    root = checkout_root()
    return root / "fmus" if root is not None else user_cache_dir()


def build_fmu(name: str, fmi_version: int = 2, cache_dir: Path | None = None, force: bool = False) -> Path:
    """The FMU of the built-in plant ``name`` for FMI ``fmi_version`` (2 or 3), built if not cached.

    Returns the path of the ``.fmu`` in ``cache_dir`` (default: :func:`default_cache_dir`). ``force`` rebuilds
    even when a cached FMU with the same source hash exists. Raises PlantError for an unknown plant, a missing C
    compiler or a failed compilation.
    """
    return build_spec_fmu(get_plant(name), fmi_version, cache_dir=cache_dir, force=force)


def build_all(cache_dir: Path | None = None, force: bool = False) -> list[Path]:
    """Build (or find in the cache) every built-in plant for FMI 2.0 and FMI 3.0; the FMU paths."""
    return [
        build_fmu(name, v, cache_dir=cache_dir, force=force) for name in sorted(builtin_plants()) for v in FMI_VERSIONS
    ]


def build_spec_fmu(spec: PlantSpec, fmi_version: int = 2, cache_dir: Path | None = None, force: bool = False) -> Path:
    """Like :func:`build_fmu` for any :class:`PlantSpec` whose ``source_dir`` holds its ``model.c``."""
    digest = source_hash(spec, fmi_version)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    target = cache / f"{spec.name}-fmi{fmi_version}-{digest[:16]}.fmu"
    if target.is_file() and not force:
        return target
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PlantError(
            f"cannot create the FMU cache directory '{cache}': {e} (set {_CACHE_ENV} to a writable directory)"
        ) from e
    compiler = find_compiler()
    token = _token(digest)
    sources = _source_files(spec, fmi_version)
    c_files = sorted(nm for nm in sources if nm.endswith(".c"))
    sources["plant_config.h"] = _config_header(spec, token).encode()
    model_description = _model_description(spec, fmi_version, token, c_files)
    if fmi_version == 3:
        sources["buildDescription.xml"] = _build_description(spec, c_files)
    library = f"binaries/{_platform_folder(fmi_version)}/{spec.name}{_shared_library_suffix()}"

    with tempfile.TemporaryDirectory(prefix=f"dcukf-build-{spec.name}-") as tmp:
        src_dir = Path(tmp) / "sources"
        src_dir.mkdir()
        for nm, content in sources.items():
            (src_dir / nm).write_bytes(content)
        out = Path(tmp) / library
        out.parent.mkdir(parents=True)
        cmd = [compiler, *CFLAGS, "-I", str(src_dir), "-o", str(out), *(str(src_dir / f) for f in c_files), *LIBS]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except OSError as e:
            raise PlantError(f"cannot run the C compiler '{compiler}': {e}") from e
        if proc.returncode != 0:
            raise PlantError(
                f"compiling the FMU of plant '{spec.name}' (FMI {fmi_version}.0) failed:\n"
                f"$ {' '.join(cmd)}\n{proc.stderr.strip()}"
            )
        if proc.stderr.strip():
            warnings.warn(
                f"compiler warnings building plant '{spec.name}' (FMI {fmi_version}.0):\n{proc.stderr.strip()}",
                PlantBuildWarning,
                stacklevel=2,
            )
        binary = out.read_bytes()

    tmp_path = cache / f".tmp-{os.getpid()}-{secrets.token_hex(8)}.fmu"
    try:
        # os.open with mode 0o666 applies the umask, as for any file the user creates (mkstemp would give 0600)
        fd = os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            members = [("modelDescription.xml", model_description), (library, binary)]
            members += [(f"sources/{nm}", sources[nm]) for nm in sorted(sources)]
            for arcname, content in members:
                info = zipfile.ZipInfo(arcname, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, content)
        os.replace(tmp_path, target)
    except BaseException as exc:
        tmp_path.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise PlantError(
                f"cannot write the FMU '{target}': {exc} (set {_CACHE_ENV} to a writable directory)"
            ) from exc
        raise
    if cache.resolve() != user_cache_dir().resolve():  # the per-user cache may be shared by other dcukf versions
        _remove_stale(cache, spec.name, fmi_version, keep=target)
    return target


def _remove_stale(cache: Path, name: str, fmi_version: int, keep: Path) -> None:
    """Delete older cached builds of the same plant and FMI version (their sources changed since)."""
    pattern = re.compile(rf"{re.escape(name)}-fmi{fmi_version}-[0-9a-f]{{16}}\.fmu\Z")
    for p in cache.iterdir():
        if p != keep and pattern.match(p.name):
            try:
                p.unlink()
            except OSError:
                pass
