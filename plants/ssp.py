"""Read an SSP 1.0 system (System Structure and Parameterization, Modelica Association) as data.

``read_system(path)`` takes an ``.ssp`` archive (``SystemStructure.ssd``, the component FMUs and ``.ssv`` files
inside) or an ``.ssd`` file with its FMUs beside it, and returns a :class:`System`: the components (each a
Co-Simulation FMU, its connectors and the parameter values bound to it), the connections (output -> input,
with the unit conversion and linear transformation that apply) and the default experiment. The SSD is
validated against the SSP 1.0 schemas that ship with fmpy (``fmpy.ssp.ssd.validate_tree``); the data is read
here because fmpy's ``read_ssd`` reads neither connector units nor the default experiment, reads only archives
and looks for the linear transformation in the wrong namespace (fmpy 0.3.32).

Every problem is one line naming the file and the SSD element: a component whose FMU is missing, a dangling
connection (unknown element or connector), a duplicate connection (two into one input), a unit mismatch
(different dimensions, or different units without definitions to convert between them), a type mismatch
(a non-Real connector, a connector whose FMU variable has another type or causality), and every SSP
feature this reader does not implement (nested systems, signal dictionaries, parameter mappings, non-linear
transformations, connections to the system's own connectors, a start time other than 0, non-Real
parameters). Only geometry, graphical notes and annotations are skipped: they do not change a simulation.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from dcukf.plants.errors import PlantError
from dcukf.plants.fmi.catalogue import Catalogue, read_catalogue

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
FMU_TYPE = "application/x-fmu-sharedlibrary"
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
_UNIT_BASES = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: elements that describe drawing only; everything else this reader does not implement is refused
_GRAPHICAL = (
    "ElementGeometry",
    "ConnectorGeometry",
    "ConnectionGeometry",
    "SystemGeometry",
    "GraphicalElements",
    "Annotations",
)


@dataclass(frozen=True)
class Connector:
    """A component's connector: ``kind`` input | output | parameter | calculatedParameter; ``unit`` as the SSD
    gives it, else the FMU variable's ('' when neither has one)."""

    name: str
    kind: str
    unit: str


@dataclass(frozen=True)
class Component:
    """One component: ``fmu`` the Co-Simulation FMU file, ``parameters`` {FMU variable: value} from its bindings
    and the system's, ``feedthrough`` {output: the inputs it depends on directly} from the FMU's ModelStructure,
    ``states`` its continuous states."""

    name: str
    source: str
    fmu: Path
    connectors: tuple[Connector, ...]
    parameters: Mapping[str, float]
    feedthrough: Mapping[str, tuple[str, ...]]
    catalogue: Catalogue = field(repr=False, compare=False)

    @property
    def states(self) -> tuple[str, ...]:
        return self.catalogue.states

    def connector(self, name: str) -> Connector | None:
        return next((c for c in self.connectors if c.name == name), None)


@dataclass(frozen=True)
class Connection:
    """Data flows from ``start`` (component, output) to ``end`` (component, input): end = factor * start +
    offset (unit conversion and linear transformation folded in). ``element`` names the SSD element."""

    start: tuple[str, str]
    end: tuple[str, str]
    factor: float
    offset: float
    unit: str
    element: str

    @property
    def label(self) -> str:
        return f"{self.start[0]}.{self.start[1]} -> {self.end[0]}.{self.end[1]}"


@dataclass(frozen=True)
class System:
    """An SSP system: ``components`` in SSD order, ``connections``, ``stop_time`` of the default experiment
    (None when the SSD gives none), ``path`` the file read."""

    path: Path
    name: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    stop_time: float | None

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise PlantError(
            f"{self.path.name}: no component '{name}'; components: {', '.join(c.name for c in self.components)}"
        )

    @property
    def component_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.components)

    def variable(self, qualified: str) -> tuple[Component, str]:
        """``component.variable`` -> (component, variable name), checked against the component's FMU."""
        comp, dot, var = qualified.partition(".")
        if not dot or not var:
            raise PlantError(
                f"{self.path.name}: '{qualified}' is not a system variable; name it component.variable "
                f"(components: {', '.join(self.component_names)})"
            )
        c = self.component(comp)
        if var not in c.catalogue.variables:
            raise PlantError(f"{self.path.name}: component '{comp}' ({c.source}) has no variable '{var}'")
        return c, var

    @property
    def states(self) -> tuple[str, ...]:
        """Every component's continuous states as ``component.variable``, SSD order."""
        return tuple(f"{c.name}.{s}" for c in self.components for s in c.states)


class _Where:
    """Formats the one-line errors: ``file: <element ...>: what``."""

    def __init__(self, path: Path):
        self.path = path

    def __call__(self, element: ET.Element | str, what: str) -> PlantError:
        return PlantError(f"{self.path}: {element if isinstance(element, str) else _describe(element)}: {what}")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _describe(el: ET.Element) -> str:
    prefix = next((p for p, uri in NS.items() if el.tag.startswith("{" + uri + "}")), "")
    attrs = " ".join(f'{k}="{v}"' for k, v in el.attrib.items() if not k.startswith("{"))
    return f"<{prefix + ':' if prefix else ''}{_local(el.tag)}{' ' + attrs if attrs else ''}>"


# ---------------------------------------------------------------------------------------------- files


def _safe_member(name: str) -> bool:
    return not (name.startswith("/") or "\\" in name or ":" in name or ".." in name.split("/"))


def extraction_dir() -> Path:
    """Where ``.ssp`` archives are extracted: ``ssp/`` in the FMU cache (:func:`dcukf.plants.build.default_cache_dir`:
    ``$DCUKF_FMU_CACHE``, the checkout's ``fmus/`` or the per-user cache), one folder per archive content."""
    from dcukf.plants.build import default_cache_dir

    return default_cache_dir() / "ssp"


def _unpack(path: Path) -> Path:
    """The folder holding the archive's members, extracted once per archive content: ``<extraction_dir>/
    <archive stem>-<SHA-256 prefix>/`` (written beside it first and renamed into place, so a reader never sees
    a half-extracted folder; a temporary folder left by a failed extraction is removed)."""
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise PlantError(f"{path}: not an SSP archive (a zip file): {exc}") from None
    with zf:
        names = zf.namelist()
        if "SystemStructure.ssd" not in names:
            raise PlantError(f"{path}: the SSP archive has no SystemStructure.ssd at its root")
        bad = [n for n in names if not _safe_member(n)]
        if bad:
            raise PlantError(f"{path}: archive member {bad[0]!r} leaves the archive or is not a relative path")
        root = extraction_dir()
        stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem)[:60] or "system"
        folder = root / f"{stem}-{digest}"
        if (folder / ".complete").is_file():
            return folder
        try:
            root.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{stem}-{digest}-", dir=root))
        except OSError as exc:
            raise PlantError(f"{path}: cannot extract the SSP archive into '{root}': {exc}") from None
        try:
            zf.extractall(tmp)
            (tmp / ".complete").write_text("")
            try:
                tmp.rename(folder)
            except OSError:  # another process extracted it first
                pass
        except OSError as exc:
            raise PlantError(f"{path}: cannot extract the SSP archive into '{root}': {exc}") from None
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        if not (folder / ".complete").is_file():
            raise PlantError(f"{path}: the SSP archive was not extracted into '{folder}'")
    return folder


def _validate(root_file: Path, label: Path) -> ET.Element:
    """Parse and validate the SSD against fmpy's copy of the SSP 1.0 schema; the parsed element tree."""
    try:
        from lxml import etree
        from fmpy.ssp.ssd import validate_tree

        tree = etree.parse(str(root_file))
    except OSError as exc:
        raise PlantError(f"{label}: cannot read: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - lxml's syntax errors
        raise PlantError(f"{label}: not well-formed XML: {exc}") from None
    try:
        validate_tree(tree.getroot(), "SystemStructureDescription.xsd")
    except Exception as exc:  # noqa: BLE001 - fmpy raises a bare Exception listing the schema errors
        lines = [ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()]
        raise PlantError(
            f"{label}: not a valid SSP 1.0 system structure description: {lines[0] if lines else exc}"
        ) from None
    return ET.parse(str(root_file)).getroot()


# ---------------------------------------------------------------------------------------------- units


def _units(root: ET.Element) -> dict[str, tuple[tuple[int, ...], float, float]]:
    """ssd:Units: name -> (base-unit exponents, factor, offset), value_in_base = factor * value + offset."""
    out = {}
    for u in root.findall("ssd:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        attrs = b.attrib if b is not None else {}
        out[u.get("name")] = (
            tuple(int(attrs.get(k, 0)) for k in _UNIT_BASES),
            float(attrs.get("factor", 1.0)),
            float(attrs.get("offset", 0.0)),
        )
    return out


def unit_conversion(units, start: str, end: str, where, el) -> tuple[float, float]:
    """(factor, offset) turning a value in unit ``start`` into unit ``end`` (``units`` as ssd:Units gives
    them: name -> (exponents, factor, offset)); ``where(el, what)`` makes the error."""
    if start == end or not start or not end:
        return 1.0, 0.0
    if start not in units or end not in units:
        missing = [u for u in (start, end) if u not in units]
        raise where(
            el,
            f"unit mismatch: '{start}' -> '{end}' and no ssd:Units definition of "
            f"{', '.join(repr(u) for u in missing)} to convert between them",
        )
    (es, fs, os_), (ee, fe, oe) = units[start], units[end]
    if es != ee:
        raise where(el, f"unit mismatch: '{start}' and '{end}' have different dimensions")
    return fs / fe, (os_ - oe) / fe


# ---------------------------------------------------------------------------------------------- parameters


def _parameter_set(el: ET.Element, where, prefix: str) -> dict[str, tuple[float, str, str]]:
    """{prefixed name: (value, unit or '', the element for errors)} of an ssv:ParameterSet."""
    out = {}
    for p in el.findall("ssv:Parameters/ssv:Parameter", NS):
        real = p.find("ssv:Real", NS)
        if real is None:
            kind = next((t for t in _TYPES if p.find(f"ssv:{t}", NS) is not None), "unknown")
            raise where(p, f"unsupported SSP feature: {kind} parameter (dcukf sets Real parameters only)")
        out[prefix + p.get("name")] = (float(real.get("value")), real.get("unit") or "", _describe(p))
    return out


def _bindings(el: ET.Element, where, folder: Path) -> dict[str, tuple[float, str, str]]:
    """The parameter values of ``el``'s ssd:ParameterBindings (in order: later bindings win), as
    :func:`_parameter_set` gives them."""
    values: dict[str, tuple[float, str, str]] = {}
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        if b.find("ssd:ParameterMapping", NS) is not None:
            raise where(b, "unsupported SSP feature: ssd:ParameterMapping (give the parameters by their names)")
        btype = b.get("type", "application/x-ssp-parameter-set")
        if btype != "application/x-ssp-parameter-set":
            raise where(b, f"unsupported SSP feature: parameter binding of type '{btype}'")
        if b.get("sourceBase", "SSD") != "SSD":
            raise where(b, "unsupported SSP feature: sourceBase 'component' (give sources relative to the SSD)")
        prefix = b.get("prefix", "")
        inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if inline is not None:
            values.update(_parameter_set(inline, where, prefix))
        src = b.get("source")
        if src is not None:
            if src.startswith("#"):
                raise where(b, "unsupported SSP feature: a parameter source referring into the SSD ('#...')")
            file = folder / src
            if not file.is_file():
                raise where(b, f"the parameter file '{src}' is missing")
            try:
                root = ET.parse(file).getroot()
            except (OSError, ET.ParseError) as exc:
                raise where(b, f"cannot read the parameter file '{src}': {exc}") from None
            if root.tag != f"{{{NS['ssv']}}}ParameterSet":
                raise where(b, f"'{src}' is not an SSP parameter set (ssv:ParameterSet)")
            values.update(_parameter_set(root, _Where(file), prefix))
    return values


# ---------------------------------------------------------------------------------------------- FMUs


def output_dependencies(fmu: Path, catalogue: Catalogue) -> dict[str, tuple[str, ...]]:
    """{output: the inputs it depends on directly} from the FMU's ModelStructure; an output without a
    ``dependencies`` attribute depends on every input (FMI 2.0 and 3.0)."""
    try:
        if fmu.is_dir():
            root = ET.parse(fmu / "modelDescription.xml").getroot()
        else:
            with zipfile.ZipFile(fmu) as zf:
                root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as exc:
        raise PlantError(f"{fmu}: cannot read its modelDescription.xml: {exc}") from None
    variables = catalogue.variables
    inputs = tuple(n for n, v in variables.items() if v.causality == "input")
    ms = root.find("ModelStructure")
    out: dict[str, tuple[str, ...]] = {}
    if ms is None:
        return {n: inputs for n, v in variables.items() if v.causality == "output"}
    if catalogue.major == 2:
        names = [sv.get("name") for sv in root.find("ModelVariables")]
        for u in ms.findall("Outputs/Unknown"):
            deps = u.get("dependencies")
            name = names[int(u.get("index")) - 1]
            out[name] = (
                inputs if deps is None else tuple(d for d in (names[int(i) - 1] for i in deps.split()) if d in inputs)
            )
    else:
        by_vr = {v.value_reference: n for n, v in variables.items()}
        for o in ms.findall("Output"):
            deps = o.get("dependencies")
            name = by_vr[int(o.get("valueReference"))]
            out[name] = (
                inputs if deps is None else tuple(d for d in (by_vr.get(int(i)) for i in deps.split()) if d in inputs)
            )
    return out


_KINDS = {
    "input": ("input",),
    "output": ("output",),
    "parameter": ("parameter",),
    "calculatedParameter": ("calculatedParameter",),
    "inout": (),
}


def _component(
    el: ET.Element, where, folder: Path, container: str, system_params: dict[str, tuple[float, str, str]]
) -> Component:
    name = el.get("name")
    ctype = el.get("type", FMU_TYPE)
    if ctype != FMU_TYPE:
        raise where(el, f"unsupported SSP feature: component type '{ctype}' (only FMUs, {FMU_TYPE})")
    impl = el.get("implementation", "any")
    if impl not in ("any", "CoSimulation"):
        raise where(el, f"unsupported SSP feature: implementation '{impl}' (components run as Co-Simulation)")
    source = el.get("source")
    if source.startswith("#"):
        raise where(el, "unsupported SSP feature: a component source referring into the SSD ('#...')")
    fmu = folder / source
    if not fmu.exists():
        raise where(el, f"missing FMU: '{source}' is not in {container}")
    try:
        cat = read_catalogue(fmu)
    except PlantError as exc:
        raise where(el, f"cannot read the FMU '{source}': {exc}") from None
    if cat.co_simulation is None:
        raise where(el, f"the FMU '{source}' has no Co-Simulation interface")
    connectors = []
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        kind = c.get("kind")
        typed = next(((t, c.find(f"ssc:{t}", NS)) for t in _TYPES if c.find(f"ssc:{t}", NS) is not None), None)
        var = cat.variables.get(c.get("name"))
        if var is None:
            raise where(c, f"component '{name}': the FMU '{source}' has no variable '{c.get('name')}'")
        if typed is not None and typed[0] != "Real":
            raise where(c, f"type mismatch: {typed[0]} connector; dcukf couples Real (Float64) values only")
        if not var.real:
            raise where(
                c,
                f"type mismatch: the FMU variable '{var.name}' is {var.type}; dcukf couples Real (Float64) values only",
            )
        if kind not in _KINDS or var.causality not in _KINDS[kind]:
            raise where(c, f"the connector kind '{kind}' does not match the FMU variable's causality '{var.causality}'")
        unit = (typed[1].get("unit") if typed is not None else None) or ""
        if unit and var.unit and unit != var.unit:
            raise where(c, f"unit mismatch: the connector says '{unit}', the FMU variable '{var.name}' '{var.unit}'")
        connectors.append(Connector(c.get("name"), kind, unit or var.unit))
    params = {**_bindings(el, where, folder)}
    params.update({k.partition(".")[2]: v for k, v in system_params.items() if k.partition(".")[0] == name})
    for p, (_, unit, elem) in params.items():
        v = cat.variables.get(p)
        if v is None or v.causality not in ("parameter", "input") and not v.state:
            raise where(el, f"parameter binding of '{p}': the FMU '{source}' has no such parameter")
        if not v.real:
            raise where(elem, f"type mismatch: the FMU variable '{p}' of '{name}' is {v.type}, the value Real")
        if unit and v.unit and unit != v.unit:
            raise where(
                elem, f"unit mismatch: the value of '{name}.{p}' is in '{unit}', the FMU variable in '{v.unit}'"
            )
    values = {p: value for p, (value, _, _) in params.items()}
    return Component(name, source, fmu, tuple(connectors), values, output_dependencies(fmu, cat), cat)


def _refuse_unsupported(system: ET.Element, where) -> None:
    for child in system:
        tag = _local(child.tag)
        if tag in ("Connectors",) and len(child):
            raise where(
                child[0],
                "unsupported SSP feature: connectors of the system itself (dcukf composes a "
                "closed system; connect component to component)",
            )
        if tag == "SignalDictionaries":
            raise where(child, "unsupported SSP feature: signal dictionaries")
        if tag == "SimulationInformation":
            raise where(
                child,
                "unsupported SSP feature: ssd:SimulationInformation (the coupling algorithm and "
                "steps are chosen in the scenario's [plant] table)",
            )
    for el in system.findall("ssd:Elements/*", NS):
        tag = _local(el.tag)
        if tag == "System":
            raise where(el, "unsupported SSP feature: nested systems (flatten the system into one level)")
        if tag != "Component":
            raise where(el, f"unsupported SSP feature: ssd:{tag}")


def read_system(path: str | Path) -> System:
    """The SSP system at ``path`` (``.ssp`` archive or ``.ssd`` file); every error is one PlantError line."""
    path = Path(path)
    if not path.exists():
        raise PlantError(f"SSP file not found: {path}")
    if path.suffix.lower() == ".ssd":
        folder, ssd = path.parent, path
    elif path.suffix.lower() == ".ssp":
        folder = _unpack(path)
        ssd = folder / "SystemStructure.ssd"
    else:
        raise PlantError(f"{path}: an SSP system is an .ssp archive or an .ssd file, not '{path.suffix}'")
    where = _Where(path)
    root = _validate(ssd, path)
    system = root.find("ssd:System", NS)
    _refuse_unsupported(system, where)
    units = _units(root)
    system_params = _bindings(system, where, folder)
    components = []
    for el in system.findall("ssd:Elements/ssd:Component", NS):
        if any(c.name == el.get("name") for c in components):
            raise where(el, f"duplicate component name '{el.get('name')}'")
        container = "the archive" if ssd is not path else f"the folder {folder}"
        components.append(_component(el, where, folder, container, system_params))
    by_name = {c.name: c for c in components}
    unknown = sorted({k.partition(".")[0] for k in system_params} - set(by_name))
    if unknown:
        raise where(system, f"parameter binding of '{unknown[0]}...': no such component")

    connections: list[Connection] = []
    ends: dict[tuple[str, str], Connection] = {}
    for el in system.findall("ssd:Connections/ssd:Connection", NS):
        if el.get("startElement") is None or el.get("endElement") is None:
            raise where(el, "unsupported SSP feature: a connection to the system's own connectors")
        sides = []
        for side in ("start", "end"):
            comp = by_name.get(el.get(f"{side}Element"))
            if comp is None:
                raise where(
                    el,
                    f"dangling connection: no component '{el.get(f'{side}Element')}' "
                    f"(components: {', '.join(by_name)})",
                )
            conn = comp.connector(el.get(f"{side}Connector"))
            if conn is None:
                raise where(
                    el, f"dangling connection: component '{comp.name}' has no connector '{el.get(f'{side}Connector')}'"
                )
            sides.append((comp, conn))
        if sides[0][1].kind == "input" and sides[1][1].kind == "output":
            sides.reverse()  # start/end do not denote the direction of the data flow (SSP 1.0, 5.3.5)
        (sc, sconn), (ec, econn) = sides
        if sconn.kind not in ("output", "parameter", "calculatedParameter") or econn.kind != "input":
            raise where(el, f"a connection runs from an output to an input, not from a {sconn.kind} to a {econn.kind}")
        if sconn.kind != "output":
            raise where(el, f"unsupported SSP feature: a connection from a {sconn.kind}")
        factor, offset = (1.0, 0.0)
        if el.get("suppressUnitConversion", "false") not in ("true", "1"):
            factor, offset = unit_conversion(units, sconn.unit, econn.unit, where, el)
        for t in el.findall("*", NS):
            tag = _local(t.tag)
            if tag == "LinearTransformation":
                a, b = float(t.get("factor", 1.0)), float(t.get("offset", 0.0))
                factor, offset = a * factor, a * offset + b
            elif tag.endswith("Transformation"):
                raise where(t, f"unsupported SSP feature: ssc:{tag} (only Real values are coupled)")
            elif tag not in _GRAPHICAL:
                raise where(t, f"unsupported SSP feature: ssd:{tag}")
        c = Connection((sc.name, sconn.name), (ec.name, econn.name), factor, offset, econn.unit, _describe(el))
        if c.end in ends:
            raise where(
                el,
                f"duplicate connection: input {ec.name}.{econn.name} is already fed by "
                f"{ends[c.end].start[0]}.{ends[c.end].start[1]}",
            )
        ends[c.end] = c
        connections.append(c)

    stop = None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = float(de.get("startTime", 0.0))
        if start != 0.0:
            raise where(de, f"unsupported SSP feature: startTime {start} (dcukf's grid starts at t = 0)")
        stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        for t in de:
            if _local(t.tag) not in _GRAPHICAL:
                raise where(t, f"unsupported SSP feature: ssd:{_local(t.tag)} in the default experiment")
    return System(path, root.get("name") or path.stem, tuple(components), tuple(connections), stop)


def connection_order(system: System) -> tuple[Connection, ...]:
    """The connections sorted so that one feeding an input a direct-feed-through output depends on comes
    before the connections that read that output (stable: SSD order among independent ones). Meaningful for
    a system without algebraic loops (cycles of direct feed-through), which its users refuse first."""
    feeds = {c.end: c for c in system.connections}
    comps = {c.name: c for c in system.components}
    done: list[Connection] = []
    seen: set[int] = set()

    def place(c: Connection) -> None:
        if id(c) in seen:
            return
        seen.add(id(c))
        for i in comps[c.start[0]].feedthrough.get(c.start[1], ()):
            up = feeds.get((c.start[0], i))
            if up is not None:
                place(up)
        done.append(c)

    for c in system.connections:
        place(c)
    return tuple(done)
