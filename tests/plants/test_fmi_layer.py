"""dcukf.plants.fmi, the one FMI layer: the catalogue, instances of both FMI versions and both interfaces, the
input cache of the Model Exchange sweeps, clear one-line errors (wrong token, missing interface or binary),
and that nothing is left behind: no temporary folder, no loaded library."""

from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dcukf.plants.errors import FmiCallError, PlantError
from dcukf.plants.fmi import open_fmu, read_catalogue
from dcukf.plants.registry import get_plant
from plants_fmi_helpers import THIRD_PARTY_MD, VERSIONS


def leftovers(folder: Path) -> list[str]:
    """What is left in the temporary folder: ours (dcukf-fmu-*), fmpy's (tmp*), anything."""
    return sorted(p.name for p in folder.iterdir())


def mapped(folder: Path) -> int:
    """Lines of /proc/self/maps naming a file below ``folder``: > 0 while an FMU binary from it is loaded."""
    with open("/proc/self/maps") as fh:
        return sum(str(folder) in line for line in fh)


def edited(src: Path, dst: Path, xml=lambda s: s, keep=lambda name: True) -> Path:
    """A copy of the FMU ``src`` with its modelDescription.xml passed through ``xml`` and only the members
    for which ``keep(name)`` holds."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if not keep(item.filename):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = xml(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def without(element: str):
    """An ``xml`` edit for :func:`edited` that drops the interface element (self-closing or not)."""

    def edit(text: str) -> str:
        out = re.sub(rf"<{element}\b[^>]*/>", "", text)
        if out == text:
            out = re.sub(rf"<{element}\b.*?</{element}>", "", text, flags=re.S)
        assert out != text
        return out

    return edit


# ---------------------------------------------------------------------------------------------- catalogue


@pytest.mark.parametrize("version", VERSIONS)
def test_catalogue_of_our_fmus(fmus, unzipped, version):
    cat = read_catalogue(fmus[("three_inertia", version)])
    assert cat.fmi_version == f"{version}.0" and cat.major == version and cat.model_name == "three_inertia"
    assert re.fullmatch(r"\{[0-9a-f-]{36}\}", cat.token)
    assert cat.co_simulation.model_identifier == cat.model_exchange.model_identifier == "three_inertia"
    assert cat.co_simulation.can_get_and_set_state and cat.model_exchange.can_serialize_state
    assert cat.scheduled_execution is None
    assert cat.states == get_plant("three_inertia").state_names and cat.n_continuous_states == 6
    assert cat.n_event_indicators == 0
    assert cat.names("input") == ("u1", "u2", "u3", "w1", "w2", "w3", "w4", "w5", "w6")
    j1 = cat.variables["J1"]
    assert (j1.causality, j1.variability, j1.start, j1.unit, j1.real, j1.state) == (
        "parameter",
        "tunable",
        "1.0",
        "kg.m2",
        True,
        False,
    )
    assert cat.variables["omega2"].state and not cat.variables["der(omega2)"].state
    assert cat.default_experiment["stop"] > cat.default_experiment["start"] == 0.0
    # an extracted directory reads the same (its path aside)
    same = read_catalogue(unzipped[("three_inertia", version)])
    assert same.variables == cat.variables and same.derivatives == cat.derivatives and same.token == cat.token
    assert same.platforms == cat.platforms


def test_catalogue_of_a_third_party_description(tmp_path):
    path = tmp_path / "counter.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", THIRD_PARTY_MD)
    cat = read_catalogue(path)
    assert cat.co_simulation.model_identifier == "counter" and cat.model_exchange is None
    assert cat.states == () and cat.derivatives == () and cat.platforms == ()
    assert [(v.name, v.type, v.start, v.real) for v in cat.variables.values()] == [
        ("n", "Integer", "3", False),
        ("gain", "Real", "2.5", True),
        ("on", "Boolean", "true", False),
    ]
    assert cat.real_names() == ("gain",) and cat.names("parameter") == ("gain",)
    with open_fmu(path) as fmu, pytest.raises(PlantError, match=r"\['n \(Integer\)'\] are not Real/Float64"):
        fmu.refs(["n"])


def test_unsupported_fmi_version_is_refused(tmp_path):
    path = tmp_path / "old.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(
            "modelDescription.xml",
            '<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" '
            'modelName="old" modelIdentifier="old" guid="{1}" numberOfContinuousStates="0" '
            'numberOfEventIndicators="0"><ModelVariables/></fmiModelDescription>',
        )
    assert read_catalogue(path).major == 1  # described, but not run
    with pytest.raises(PlantError, match="FMU 'old.fmu': FMI 1.0 is not supported; valid: 2.0, 3.0"):
        open_fmu(path)


# ---------------------------------------------------------------------------------------------- instances


@pytest.mark.parametrize("version", VERSIONS)
def test_co_simulation_instance(fmus, version):
    with open_fmu(fmus[("wac", version)]) as fmu:
        states, noise = fmu.refs(["x1", "x2"]), fmu.refs(["w1", "w2"])
        with fmu.instantiate("cs", "one") as a, fmu.instantiate("cs", "two") as b:
            a.initialize(0.0, {"x1": 0.5})
            b.initialize(0.0, {"x1": 0.5})
            out = np.full(2, np.nan)
            assert a.get_reals(states, out=out) is out and out.tolist() == [0.5, 0.0]
            a.set_reals(noise, [0.0, 1.0])  # w2 drives x2: only a moves differently
            for k in range(5):
                a.do_step(k * 0.1, 0.1)
                b.do_step(k * 0.1, 0.1)
            xa, xb = a.get_reals(states), b.get_reals(states)
            assert xa[1] - xb[1] == pytest.approx(0.5, rel=0.2)  # dx2 = ... + w2 over 0.5 s
            a.initialize(0.0, {"x1": 0.5})  # reset and initialized again: the same start as b
            np.testing.assert_array_equal(a.get_reals(states), [0.5, 0.0])
            with pytest.raises(
                PlantError,
                match=r"instance 'one': fmi\dSetContinuousStates is not a "
                r"Co-Simulation call",
            ):
                a.derivatives(np.zeros(2))
        with pytest.raises(PlantError, match="instance 'one': the instance is closed"):
            a.do_step(0.5, 0.1)
        with pytest.raises(PlantError, match="instance 'two': the instance is closed"):
            b.initialize()


@pytest.mark.parametrize("version", VERSIONS)
def test_model_exchange_sweeps_set_inputs_only_where_they_change(fmus, version):
    spec = get_plant("three_inertia")
    rng = np.random.default_rng(version)
    with open_fmu(fmus[("three_inertia", version)]) as fmu, fmu.instantiate("me") as me:
        me.initialize()
        u = fmu.refs(["u1", "u2", "u3"])
        channels = fmu.refs(spec.channel_names)
        X = rng.standard_normal((4, 5, 6))
        U = np.repeat(rng.standard_normal((4, 1, 3)), 5, axis=1)  # one input per run, shared by its points
        U[2, 3:] = 7.0  # ... and a change inside a run
        dx = me.derivatives(X, U, inputs=u)
        np.testing.assert_allclose(dx, spec.f(X, U, None), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(
            me.outputs(X, channels, U, inputs=u), spec.h(spec.channel_names, X), rtol=1e-14, atol=1e-14
        )
        # U None keeps the inputs last set (U[-1, -1]); a (3,) U broadcasts to every point
        np.testing.assert_allclose(me.derivatives(X), spec.f(X, U[-1, -1], None), rtol=1e-14, atol=1e-14)
        b = rng.standard_normal(3)
        np.testing.assert_allclose(me.derivatives(X[0], b, inputs=u), spec.f(X[0], b, None), rtol=1e-14, atol=1e-14)
        # whatever else changes the inputs invalidates the skip of the first point of the next sweep
        state = me.get_state()  # inputs b
        me.set_reals(u, [1.0, 2.0, 3.0])
        np.testing.assert_allclose(me.derivatives(X[0], b, inputs=u), spec.f(X[0], b, None), rtol=1e-14, atol=1e-14)
        me.derivatives(X[0], np.zeros(3), inputs=u)
        me.set_state(state)  # inputs b again
        me.free_state(state)
        np.testing.assert_allclose(
            me.derivatives(X[0], np.zeros(3), inputs=u), spec.f(X[0], np.zeros(3), None), rtol=1e-14, atol=1e-14
        )
        with pytest.raises(PlantError, match=r"states have shape \(5, 4\); this FMU has n = 6"):
            me.derivatives(X[0, :, :4])
        with pytest.raises(PlantError, match=r"inputs have shape \(2,\), which does not broadcast to \(5, 3\)"):
            me.derivatives(X[0], np.zeros(2), inputs=u)
        with pytest.raises(PlantError, match="is not a Model Exchange call"):
            me.do_step(0.0, 0.1)


# ---------------------------------------------------------------------------------------------- errors


@pytest.mark.parametrize("interface", ["cs", "me"])
@pytest.mark.parametrize("version", VERSIONS)
def test_a_wrong_token_is_one_clear_line_and_leaves_nothing(fmus, version, interface, tmp_path, private_tmp):
    src = fmus[("wac", version)]
    token = read_catalogue(src).token
    bad = edited(
        src, tmp_path / "wrong_token.fmu", xml=lambda s: s.replace(token, "{00000000-0000-0000-0000-000000000000}")
    )
    call = {
        2: "fmi2Instantiate",
        3: "fmi3InstantiateCoSimulation" if interface == "cs" else "fmi3InstantiateModelExchange",
    }[version]
    with open_fmu(bad) as fmu:
        assert leftovers(private_tmp) == [fmu.directory.name] and fmu.directory.name.startswith("dcukf-fmu-")
        with pytest.raises(FmiCallError) as info:
            fmu.instantiate(interface, "truth0")
        assert mapped(fmu.directory) == 0  # the failed instantiation released the library handle
    err = info.value
    assert (err.fmu, err.instance, err.call, err.status) == ("wrong_token.fmu", "truth0", call, None)
    text = str(err)
    assert "\n" not in text
    assert text.startswith(f"FMU 'wrong_token.fmu', instance 'truth0': {call} failed (it returned NULL): ")
    assert "{00000000-0000-0000-0000-000000000000}" in text and "does not match" in text and token in text
    assert leftovers(private_tmp) == []


def test_missing_interface_binary_or_file_is_named(fmus, tmp_path):
    src = fmus[("wac", 2)]
    with open_fmu(edited(src, tmp_path / "cs_only.fmu", xml=without("ModelExchange"))) as fmu:
        with pytest.raises(
            PlantError, match="FMU 'cs_only.fmu' has no Model Exchange interface; it offers Co-Simulation$"
        ):
            fmu.instantiate("me")
        with pytest.raises(PlantError, match="interface 'co-simulation' is not known; valid: 'cs', 'me'"):
            fmu.instantiate("co-simulation")
    me_only = edited(fmus[("wac", 3)], tmp_path / "me_only.fmu", xml=without("CoSimulation"))
    with (
        open_fmu(me_only) as fmu,
        pytest.raises(PlantError, match="has no Co-Simulation interface; it offers Model Exchange"),
    ):
        fmu.instantiate("cs")
    no_binary = edited(src, tmp_path / "sources_only.fmu", keep=lambda name: not name.startswith("binaries/"))
    with (
        open_fmu(no_binary) as fmu,
        pytest.raises(
            PlantError,
            match=r"FMU 'sources_only.fmu' has no binary for this platform \(linux64\): "
            r"binaries/linux64/wac.so is missing; it has: c-code",
        ),
    ):
        fmu.instantiate("cs")
    with pytest.raises(PlantError, match="FMU file not found: .*nowhere.fmu"):
        open_fmu(tmp_path / "nowhere.fmu")


def test_a_failing_extraction_leaves_nothing(fmus, tmp_path, private_tmp):
    """A member whose stored bytes are damaged (CRC mismatch): the catalogue reads fine, extraction fails."""
    path = tmp_path / "damaged_member.fmu"
    payload = b"a member that will not survive its CRC check " * 20
    with zipfile.ZipFile(fmus[("wac", 2)]) as zin, zipfile.ZipFile(path, "w") as zout:
        zout.writestr("modelDescription.xml", zin.read("modelDescription.xml"))
        zout.writestr("resources/data.txt", payload)  # stored uncompressed
    raw = path.read_bytes()
    i = raw.index(payload)
    path.write_bytes(raw[:i] + b"X" + raw[i + 1 :])
    with pytest.raises(PlantError, match="FMU 'damaged_member.fmu': cannot extract .*CRC"):
        open_fmu(path)
    assert leftovers(private_tmp) == []


# ---------------------------------------------------------------------------------------------- cleanup


@pytest.mark.parametrize("version", VERSIONS)
def test_close_frees_every_instance_and_removes_the_folder(fmus, version, private_tmp):
    fmu = open_fmu(fmus[("three_inertia", version)])
    folder = fmu.directory
    instances = [fmu.instantiate("cs", "a"), fmu.instantiate("me", "b"), fmu.instantiate("cs", "c")]
    instances[0].initialize()
    instances[1].initialize()
    instances[2].close()
    assert mapped(folder) > 0 and leftovers(private_tmp) == [folder.name]
    fmu.close()
    assert mapped(folder) == 0 and not folder.exists() and leftovers(private_tmp) == []
    fmu.close()  # idempotent
    for inst in instances:
        inst.close()  # idempotent too
    with pytest.raises(PlantError, match="instance 'b': the instance is closed"):
        instances[1].derivatives(np.zeros(6))
    with pytest.raises(PlantError, match="is closed; open it again to instantiate"):
        fmu.instantiate("cs")
    with pytest.raises(RuntimeError, match="inside"):  # the context manager removes it when its block raises
        with open_fmu(fmus[("three_inertia", version)]) as again:
            again.instantiate("me").initialize()
            raise RuntimeError("inside")
    assert mapped(again.directory) == 0 and leftovers(private_tmp) == []


def test_an_extracted_directory_is_used_in_place_and_kept(unzipped, private_tmp):
    folder = unzipped[("wac", 3)]
    before = sorted(p.name for p in folder.rglob("*"))
    with open_fmu(folder) as fmu:
        assert fmu.directory == folder
        with fmu.instantiate("me") as me:
            me.initialize()
            np.testing.assert_allclose(me.derivatives([0.0, 1.0]), [1.0, -0.2], rtol=1e-15)
    assert sorted(p.name for p in folder.rglob("*")) == before and leftovers(private_tmp) == []
    assert mapped(folder) == 0
    shutil.copytree(folder, private_tmp.parent / "copy")  # still a complete FMU
    assert read_catalogue(private_tmp.parent / "copy").model_name == "wac"


@pytest.mark.parametrize(
    "entry,why",
    [
        ("binaries\\linux64\\m.so", "uses backslashes"),
        ("/etc/m.so", "is an absolute path"),
        ("../m.so", "leaves the archive"),
    ],
)
def test_zip_entries_fmpy_refuses_are_reported_by_the_catalogue(tmp_path, entry, why):
    """Found before anything runs (`dcukf fmu info`, scenario loading): entries fmpy would refuse to extract."""
    import zipfile as zf
    from dcukf.plants.errors import PlantError
    from dcukf.plants.fmi import read_catalogue
    from dcukf.plants.fmu_info import describe

    bad = tmp_path / "bad.fmu"
    with zf.ZipFile(bad, "w") as z:
        z.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{x}"/>')
        z.writestr(entry, b"\0")
    for read in (read_catalogue, describe):
        with pytest.raises(PlantError, match=f"zip entry .* {why}"):
            read(bad)
