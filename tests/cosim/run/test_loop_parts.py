"""The tick loop's public parts (``cosim.run``: streams, exchange, manipulators) and the HELICS federates built
from them."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.exchange import NeighbourTable, gather, slot_links
from dcukf.cosim.run.manipulators import Manipulator, Manipulators
from dcukf.cosim.run.resolve import load_scenario
from dcukf.cosim.run.streams import RunStreams

ROOT = Path(__file__).resolve().parents[3]


def _private_imports(folder: Path) -> list[str]:
    """'file:line name' for every ``from dcukf... import _name`` under ``folder``."""
    out = []
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("dcukf"):
                out += [
                    f"{path.relative_to(ROOT)}:{node.lineno} {a.name}" for a in node.names if a.name.startswith("_")
                ]
    return out


def test_the_helics_federates_and_the_loop_import_no_private_name():
    assert _private_imports(ROOT / "cosim" / "distributed") == []
    assert _private_imports(ROOT / "cosim" / "run") == []


def test_the_loop_reads_no_scenario_key_and_fits_one_screen():
    src = (ROOT / "cosim" / "run" / "master.py").read_text(encoding="utf-8")
    fn = next(n for n in ast.parse(src).body if isinstance(n, ast.FunctionDef) and n.name == "run_batch")
    assert not [n for n in ast.walk(fn) if isinstance(n, ast.Attribute) and n.attr == "scenario"]
    assert fn.end_lineno - fn.lineno < 75


@pytest.fixture(scope="module")
def wac():
    setup = assemble(load_scenario("wac_multirate").with_overrides(runs=2, duration="1"))
    yield setup
    setup.close()


def test_group_table_and_per_node_gather_agree(wac):
    """The master's table (K, B, L) of a group and the per-node gather of a HELICS node block give the same
    delivered flags for every slot."""
    links = wac.network.directed_links()
    index = {lk: i for i, lk in enumerate(links)}
    rng = np.random.default_rng(3)
    mask = rng.random((len(links), 2)) < 0.5
    for spec in wac.estimators:
        group = spec.build(2)
        if not group.rounds:
            continue
        table = NeighbourTable(group, links)
        got = table.gather(mask, True)
        ids, valid = group.neighbour_table()
        for l, v in enumerate(group.nodes):
            rows = slot_links(index, int(v), [int(j) for j in ids[l]], valid[l])
            np.testing.assert_array_equal(got[:, :, l], gather(mask, rows, True))
            for k, j in enumerate(ids[l]):
                expect = mask[index[(int(j), int(v))]] if valid[l, k] and int(j) != int(v) else np.ones(2, bool)
                np.testing.assert_array_equal(got[k, :, l], expect)


def test_run_streams_do_not_depend_on_the_batch_or_the_chunk():
    kw = dict(
        x0_mean=np.zeros(3),
        x0_chol=np.eye(3),
        process_std=np.array([0.1, 0.2]),
        sensor_std=[np.array([1.0]), np.array([2.0, 3.0])],
    )
    whole = RunStreams(7, [0, 1, 2], 50, chunk=50, **kw)
    parts = RunStreams(7, [2, 1], 50, chunk=7, **kw)
    for t in range(50):
        np.testing.assert_array_equal(parts.process(t), whole.process(t)[[2, 1]])
        np.testing.assert_array_equal(parts.sensor(t), whole.sensor(t)[[2, 1]])
    np.testing.assert_array_equal(parts.x0, whole.x0[[2, 1]])
    with pytest.raises(ValueError, match="tick order"):
        parts.process(3)


def test_manipulators_and_their_masks():
    class Up(Manipulator):
        def __init__(self, m):
            self.m = m

        def links_up(self, tick):
            return self.m

    a, b = np.array([[True, False]]), np.array([[True, True]])
    assert Manipulators([]).links_up(0) is None
    np.testing.assert_array_equal(Manipulators([Up(a), Up(None), Up(b)]).links_up(0), a)
