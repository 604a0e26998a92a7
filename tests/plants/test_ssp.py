"""The SSP reader (plants/ssp.py): the built-in drive read from its archive and from an .ssd beside its FMUs;
parameter bindings (inline, .ssv, system level with a prefix), unit conversions and linear transformations
folded into each connection; every bad-input class a one-line error naming the file and the SSD element."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import pytest

from dcukf.plants.drive.system import SSD_FILE, build_system
from dcukf.plants.errors import PlantError
from dcukf.plants.ssp import read_system

TEXT = SSD_FILE.read_text()


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    return build_system(cache_dir=tmp_path_factory.mktemp("ssp_cache"))


@pytest.fixture
def folder(archive, tmp_path) -> Path:
    """An unpacked copy of the archive: write an SSD variant beside the FMUs with ``write``."""
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(tmp_path)
    return tmp_path


def write(folder: Path, text: str) -> Path:
    p = folder / "variant.ssd"
    p.write_text(text)
    return p


def one_line_error(path: Path, *needles: str) -> str:
    with pytest.raises(PlantError) as info:
        read_system(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    for n in needles:
        assert n in msg, msg
    return msg


def test_archive_and_folder_read_the_same_system(archive, folder):
    a, b = read_system(archive), read_system(folder / "SystemStructure.ssd")
    assert a.component_names == b.component_names == ("inertia1", "inertia2", "inertia3", "shaft1", "shaft2")
    assert [c.label for c in a.connections] == [c.label for c in b.connections]
    assert len(a.connections) == 12 and a.stop_time == 60.0
    assert a.states == tuple(f"inertia{i}.{v}" for i in (1, 2, 3) for v in ("th", "omega"))
    assert [dict(c.parameters) for c in a.components] == [
        {"J": 1.0},
        {"J": 2.0},
        {"J": 1.0},
        {"k": 1.0, "d": 0.05},
        {"k": 1.0, "d": 0.05},
    ]
    assert a.component("shaft1").feedthrough["tau_a"] == ("th_a", "omega_a", "th_b", "omega_b")
    assert a.component("inertia1").feedthrough == {"th": (), "omega": ()}


def test_ssv_file_with_a_prefix_binds_at_system_level(folder):
    (folder / "resources" / "drive.ssv").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'version="1.0" name="p"><ssv:Parameters>'
        '<ssv:Parameter name="J"><ssv:Real value="3.5"/></ssv:Parameter>'
        "</ssv:Parameters></ssv:ParameterSet>\n"
    )
    binding = (
        '<ssd:ParameterBindings><ssd:ParameterBinding source="resources/drive.ssv" prefix="inertia2."/>'
        "</ssd:ParameterBindings>\n    <ssd:Elements>"
    )
    sys_ = read_system(write(folder, TEXT.replace("    <ssd:Elements>", binding, 1)))
    assert sys_.component("inertia2").parameters["J"] == 3.5
    assert sys_.component("inertia1").parameters["J"] == 1.0


def test_linear_transformation_folds_into_the_connection(folder):
    text = TEXT.replace(
        '<ssd:Connection startElement="inertia1" startConnector="th" endElement="shaft1" endConnector="th_a"/>',
        '<ssd:Connection startElement="inertia1" startConnector="th" endElement="shaft1" '
        'endConnector="th_a"><ssc:LinearTransformation factor="2.0" offset="0.5"/></ssd:Connection>',
    )
    c = read_system(write(folder, text)).connections[0]
    assert (c.label, c.factor, c.offset, c.unit) == ("inertia1.th -> shaft1.th_a", 2.0, 0.5, "rad")
    # a connector whose unit differs from its FMU variable's is a unit mismatch
    text = TEXT.replace(
        '<ssd:Connector name="th_a" kind="input"><ssc:Real unit="rad"/>',
        '<ssd:Connector name="th_a" kind="input"><ssc:Real unit="mrad"/>',
    )
    one_line_error(write(folder, text), "unit mismatch", "mrad", 'name="th_a"')


def test_unit_conversion_between_defined_units():
    # the built-in FMUs declare their units, so connectors cannot differ from them: the arithmetic directly
    from dcukf.plants.ssp import unit_conversion

    units = {
        "rad": ((0, 0, 0, 0, 0, 0, 0, 1), 1.0, 0.0),
        "mrad": ((0, 0, 0, 0, 0, 0, 0, 1), 0.001, 0.0),
        "degC": ((0, 0, 0, 0, 1, 0, 0, 0), 1.0, 273.15),
        "K": ((0, 0, 0, 0, 1, 0, 0, 0), 1.0, 0.0),
    }
    assert unit_conversion(units, "rad", "mrad", None, None) == pytest.approx((1000.0, 0.0))
    assert unit_conversion(units, "degC", "K", None, None) == pytest.approx((1.0, 273.15))


@pytest.mark.parametrize(
    "old, new, needles",
    [
        (
            'source="resources/shaft.fmu"',
            'source="resources/gearbox.fmu"',
            ("missing FMU", "gearbox.fmu", 'name="shaft1"'),
        ),
        (
            'startElement="inertia1" startConnector="th" endElement="shaft1"',
            'startElement="inertia9" startConnector="th" endElement="shaft1"',
            ("dangling connection", "inertia9"),
        ),
        (
            'startElement="inertia1" startConnector="omega" endElement="shaft1"',
            'startElement="inertia1" startConnector="speed" endElement="shaft1"',
            ("dangling connection", "speed"),
        ),
        (
            'startConnector="th" endElement="shaft1" endConnector="th_b"',
            'startConnector="th" endElement="shaft1" endConnector="th_a"',
            ("duplicate connection", "shaft1.th_a", "inertia1.th"),
        ),
        (
            'startConnector="omega" endElement="shaft1" endConnector="omega_a"',
            'startConnector="omega" endElement="shaft1" endConnector="th_a"',
            ("unit mismatch", "'rad/s' -> 'rad'"),
        ),
        (
            '<ssd:Connector name="tau_r" kind="input"><ssc:Real unit="N.m"/>',
            '<ssd:Connector name="tau_r" kind="input"><ssc:Integer/>',
            ("type mismatch", "Integer", 'name="tau_r"'),
        ),
        (
            '<ssd:Connector name="tau_r" kind="input"><ssc:Real unit="N.m"/>',
            '<ssd:Connector name="tau_r" kind="input"><ssc:Real unit="rad"/>',
            ("unit mismatch", 'name="tau_r"'),
        ),
        ('startTime="0.0"', 'startTime="1.0"', ("unsupported SSP feature", "startTime", "DefaultExperiment")),
        (
            'endConnector="th_a"/>',
            'endConnector="th_a"><ssc:BooleanMappingTransformation><ssc:MapEntry source="true" target="false"/>'
            "</ssc:BooleanMappingTransformation></ssd:Connection>",
            ("unsupported SSP feature", "BooleanMappingTransformation"),
        ),
        (
            "    </ssd:Elements>",
            '      <ssd:System name="sub"/>\n    </ssd:Elements>',
            ("unsupported SSP feature", "nested systems", 'name="sub"'),
        ),
        (
            '<ssv:Parameter name="J"><ssv:Real value="2.0"/>',
            '<ssv:Parameter name="J"><ssv:Integer value="2"/>',
            ("unsupported SSP feature", "Integer parameter"),
        ),
        (
            '<ssv:Parameter name="J"><ssv:Real value="2.0"/>',
            '<ssv:Parameter name="Jx"><ssv:Real value="2.0"/>',
            ("no such parameter", "Jx", 'name="inertia2"'),
        ),
        ('<ssd:System name="drive"', '<ssd:System name="drive" speed="1"', ("not a valid SSP 1.0", "speed")),
        ("<ssd:Elements>", "<ssd:Elementz>", ("not well-formed XML",)),
        (
            '<ssv:Parameter name="J"><ssv:Real value="2.0"/>',
            '<ssv:Parameter name="J"><ssv:Real value="2.0" unit="g"/>',
            ("unit mismatch", "'g'", "kg.m2", 'ssv:Parameter name="J"'),
        ),
    ],
)
def test_bad_input_is_one_line_naming_file_and_element(folder, old, new, needles):
    assert old in TEXT
    one_line_error(write(folder, TEXT.replace(old, new, 1)), *needles)


def test_missing_fmu_in_an_archive(folder, tmp_path):
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.write(folder / "SystemStructure.ssd", "SystemStructure.ssd")
        zf.write(folder / "resources" / "inertia.fmu", "resources/inertia.fmu")
    msg = one_line_error(bad, "missing FMU", "resources/shaft.fmu", "the archive")
    assert 'name="shaft1"' in msg


def test_not_an_ssp(tmp_path):
    p = tmp_path / "x.ssp"
    p.write_text("hello")
    one_line_error(p, "not an SSP archive")
    shutil.copy(SSD_FILE, tmp_path / "y.ssd")  # FMUs not beside it
    one_line_error(tmp_path / "y.ssd", "missing FMU", "the folder")


def test_fmu_info_describes_a_system(archive, capsys):
    from dcukf.commands.cli import main

    assert main(["fmu", "info", str(archive)]) == 0
    out = capsys.readouterr().out
    assert "Components (5):" in out and "Connections (12):" in out and "Parameters (7):" in out
    assert "shaft1.tau_b -> inertia2.tau_l" in out and "inertia2.J" in out
    shaft = next(line for line in out.splitlines() if line.strip().startswith("shaft1 "))
    assert "tau_a, tau_b, twist" in shaft  # its feed-through outputs


def test_an_archive_is_extracted_once_into_the_cache_keyed_by_its_hash(archive, tmp_path, private_tmp, monkeypatch):
    """Extraction goes to <FMU cache>/ssp/<stem>-<sha256 prefix>/, never to the temporary folder; the same
    content reuses its folder, another content gets its own, and no half-extracted folder is left."""
    import hashlib

    from dcukf.plants.ssp import extraction_dir

    cache = tmp_path / "cache"
    monkeypatch.setenv("DCUKF_FMU_CACHE", str(cache))
    assert extraction_dir() == cache / "ssp"
    first = read_system(archive)
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()[:16]
    folder = cache / "ssp" / f"{archive.stem}-{digest}"
    assert first.component("inertia1").fmu.parent.parent == folder and (folder / ".complete").is_file()
    copy = tmp_path / "same.ssp"
    shutil.copyfile(archive, copy)
    assert read_system(copy).component("shaft1").fmu.parent.parent == cache / "ssp" / f"same-{digest}"
    assert read_system(archive).component("inertia1").fmu == first.component("inertia1").fmu  # reused
    other = tmp_path / "other.ssp"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(other, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name))
        dst.writestr("documentation/readme.txt", "another content, another hash")
    read_system(other)
    assert sorted(p.name for p in (cache / "ssp").iterdir()) == sorted(
        [folder.name, f"same-{digest}", f"other-{hashlib.sha256(other.read_bytes()).hexdigest()[:16]}"]
    )
    assert list(private_tmp.iterdir()) == []  # nothing left in the temporary folder
