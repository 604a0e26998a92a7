"""An .ssp archive written by another tool (pyssp-standard 0.9.1, MIT) loads and runs: the drive's two FMUs,
an SSD with the five components and twelve connections, and an .ssv file bound at system level, all made with
pyssp-standard's writer; dcukf's reader gives the same system as the built-in SSD, and co-simulated it gives
the built-in system's truth bit for bit."""

from __future__ import annotations

import zipfile
from fractions import Fraction

import numpy as np
import pytest

pytest.importorskip("pyssp_standard")

from pyssp_standard.common_content_ssc import TypeReal  # noqa: E402
from pyssp_standard.ssd import Component, Connection, Connector, DefaultExperiment, ParameterBinding, System  # noqa: E402
from pyssp_standard.ssp import SSP  # noqa: E402
from pyssp_standard.ssv import SSV  # noqa: E402

from dcukf.cosim.core.coupling import SystemPlant, plan_coupling  # noqa: E402
from dcukf.plants.drive.system import build_system  # noqa: E402
from dcukf.plants.ssp import read_system  # noqa: E402

INERTIA = (
    ("th", "output", "rad"),
    ("omega", "output", "rad/s"),
    ("tau_l", "input", "N.m"),
    ("tau_r", "input", "N.m"),
    ("u", "input", "N.m"),
)
SHAFT = (
    ("th_a", "input", "rad"),
    ("omega_a", "input", "rad/s"),
    ("th_b", "input", "rad"),
    ("omega_b", "input", "rad/s"),
    ("tau_a", "output", "N.m"),
    ("tau_b", "output", "N.m"),
    ("twist", "output", "rad"),
)


def write_with_pyssp(folder, fmus) -> "Path":  # noqa: F821
    ssv_path = folder / "drive.ssv"
    with SSV(ssv_path, mode="w") as ssv:
        for i, J in ((1, 1.0), (2, 2.0), (3, 1.0)):
            ssv.add_parameter(f"inertia{i}.J", value=J, unit="kg.m2")
        for j in (1, 2):
            ssv.add_parameter(f"shaft{j}.k", value=1.0, unit="N.m/rad")
            ssv.add_parameter(f"shaft{j}.d", value=0.05, unit="N.m.s/rad")
    target = folder / "drive.ssp"
    with SSP(target, mode="w") as ssp:
        for f in fmus:
            ssp.add_resource(f)
        ssp.add_resource(ssv_path)
        with ssp.system_structure as ssd:
            ssd.name, ssd.version = "drive_by_pyssp", "1.0"
            system = System(name="drive")
            for name, fmu, conns in [
                *((f"inertia{i}", "inertia.fmu", INERTIA) for i in (1, 2, 3)),
                *((f"shaft{j}", "shaft.fmu", SHAFT) for j in (1, 2)),
            ]:
                c = Component()
                c.name, c.component_type, c.source = name, "application/x-fmu-sharedlibrary", f"resources/{fmu}"
                c.connectors = [Connector(name=n, kind=k, type_=TypeReal(u)) for n, k, u in conns]
                system.elements.append(c)
            for j in (1, 2):
                a, b, s = f"inertia{j}", f"inertia{j + 1}", f"shaft{j}"
                for args in (
                    (a, "th", s, "th_a"),
                    (a, "omega", s, "omega_a"),
                    (b, "th", s, "th_b"),
                    (b, "omega", s, "omega_b"),
                    (s, "tau_a", a, "tau_r"),
                    (s, "tau_b", b, "tau_l"),
                ):
                    system.connections.append(
                        Connection(
                            start_element=args[0], start_connector=args[1], end_element=args[2], end_connector=args[3]
                        )
                    )
            system.parameter_bindings = [ParameterBinding(source="resources/drive.ssv")]
            ssd.system = system
            de = DefaultExperiment()
            de.start_time, de.stop_time = 0.0, 60.0
            ssd.default_experiment = de
    return target


def test_archive_written_by_pyssp_standard_loads_and_runs(tmp_path):
    builtin = build_system(cache_dir=tmp_path / "cache")
    with zipfile.ZipFile(builtin) as zf:
        zf.extractall(tmp_path / "parts")
    fmus = [tmp_path / "parts" / "resources" / f for f in ("inertia.fmu", "shaft.fmu")]
    (tmp_path / "out").mkdir()
    other = read_system(write_with_pyssp(tmp_path / "out", fmus))
    ours = read_system(builtin)
    assert other.name == "drive_by_pyssp" and other.stop_time == 60.0
    assert other.component_names == ours.component_names
    assert [c.label for c in other.connections] == [c.label for c in ours.connections]
    assert [dict(c.parameters) for c in other.components] == [dict(c.parameters) for c in ours.components]
    x0 = np.array([[0.3, 0.1, -0.2, 0.4, 0.5, -0.3]])
    truths = []
    for system in (other, ours):
        with SystemPlant(
            system, plan_coupling(system, "jacobi"), 1, Fraction(1, 20), states=system.states, outputs=["shaft2.twist"]
        ) as sp:
            sp.reset(x0)
            for k in range(1, 41):
                sp.step(k, None)
            assert not sp.failures
            truths.append(np.concatenate([sp.x[0], sp.y[0]]))
    np.testing.assert_array_equal(truths[0], truths[1])
