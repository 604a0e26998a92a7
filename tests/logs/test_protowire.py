"""The protobuf wire format of log format 2: the batch encoder gives, run by run, exactly the bytes of the
one-message encoder; the vectorized decoder gives back what was written, also for messages of one length but
different structures; the official protobuf runtime reads the same values."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.logs import messages as M
from dcukf.logs.errors import LogError
from dcukf.logs.protospec import field_names, protocol
from dcukf.logs.protowire import BatchEncoder, decode_many, encode
from dcukf.logs.reader import decode_protobuf
from dcukf.logs.schemas import DIAGNOSTICS, ESTIMATE

P = protocol(("a", "b", "c"))
T = P.messages
B = 4
rng = np.random.default_rng(3)


def _same(kind: str, batch, single) -> None:
    out = BatchEncoder(T, T[kind]).encode(*batch, B)
    assert len(out) == B
    for b in range(B):
        assert out[b] == encode(T, T[kind], single(b)), f"{kind}: run {b} differs"


def test_batch_encoder_equals_the_one_message_encoder_for_every_kind():
    x = rng.standard_normal((B, 3))
    w = rng.standard_normal((B, 3))
    u = rng.standard_normal((B, 2))
    _same("Truth", M.truth_batch(1, 0.1, x, w, u), lambda b: M.truth(1, 0.1, x[b], w[b], u[b]))
    _same("Truth", M.truth_batch(1, 0.1, x, w[:, :0], None), lambda b: M.truth(1, 0.1, x[b], np.zeros(0)))
    y = rng.standard_normal((B, 2))
    _same(
        "Sensor",
        M.sensor_batch(2, 0.2, y, y, ["s"], ["h1", "h2"]),
        lambda b: M.sensor(2, 0.2, y[b], y[b], ["s"], ["h1", "h2"]),
    )
    xe = rng.standard_normal((B, 2, 3))
    A = rng.standard_normal((B, 2, 3, 3))
    Pm = A @ np.swapaxes(A, -1, -2) + np.eye(3)
    Pm[1, 0, 0, 0] = np.nan  # a run with a non-finite covariance
    div = rng.random((B, 2)) < 0.5
    truth = rng.standard_normal((B, 3))
    derived = M.estimate_fields(xe, Pm, truth[:, None, :])
    _same(
        "Estimate",
        M.estimate_batch(3, 0.3, [1, 2], xe, Pm, div, derived),
        lambda b: M.estimate(3, 0.3, [1, 2], xe[b], Pm[b], div[b], truth=truth[b]),
    )
    dl = rng.integers(0, 3, (B, 3))
    _same(
        "Network",
        M.network_batch(4, 0.4, [1, 2], np.array([5, 6]), [(1, 2), (2, 1), (1, 1)], dl, 2 - dl),
        lambda b: M.network(4, 0.4, [1, 2], [5, 6], [(1, 2), (2, 1), (1, 1)], dl[b], 2 - dl[b]),
    )
    _same(
        "Network",
        M.network_batch(4, 0.4, [0], np.array([0]), [], np.zeros((B, 0)), np.zeros((B, 0))),
        lambda b: M.network(4, 0.4, [0], [0], [], [], []),
    )
    d = [
        {
            "F": rng.standard_normal((B, 3, 3)),
            "foo": rng.standard_normal((B, 4)),
            "nis": rng.random(B),
            "S": rng.standard_normal((B, 2)),
            "sensors": ["s1", "s2"],
        },  # S not a matrix: goes to extra
        {},
        {
            "M": rng.standard_normal((B, 3, 3)),
            "P_ob": rng.standard_normal((B, 2, 2)),
            "innovation": rng.standard_normal((B, 1)),
        },
    ]
    _same(
        "Diagnostics",
        M.diagnostics_batch(5, 0.5, [1, 2, 3], d, B),
        lambda b: M.diagnostics(
            5, 0.5, [1, 2, 3], [{k: (v if k == "sensors" else v[b]) for k, v in dd.items()} for dd in d]
        ),
    )


def test_a_structure_key_that_does_not_match_is_an_error():
    enc = BatchEncoder(T, T["Truth"])
    x = np.zeros((B, 3))
    enc.encode(*M.truth_batch(0, 0.0, x, x, None), B)
    key, first, cols = M.truth_batch(0, 0.0, x, np.zeros((B, 2)), None)
    with pytest.raises(LogError, match="structure key does not match"):
        enc.encode((3, 3, 0), first, cols, B)  # the key of the first structure, with other lengths


def test_decoder_separates_structures_of_equal_length_and_returns_the_values():
    F = rng.standard_normal((2, 2))
    H = rng.standard_normal((2, 2))
    a = encode(T, T["Diagnostics"], M.diagnostics(0, 0.0, [1], [{"F": F}]))
    b = encode(T, T["Diagnostics"], M.diagnostics(1, 0.1, [1], [{"H": H}]))
    assert len(a) == len(b) and a != b
    got = decode_protobuf([a, b, a], [0, 1, 2], "dcukf.Diagnostics", P.descriptor_set(), DIAGNOSTICS, "test")
    np.testing.assert_array_equal(got["F"][0, 0], F)
    np.testing.assert_array_equal(got["H"][1, 0], H)
    assert np.isnan(got["F"][1]).all() and np.isnan(got["H"][0]).all() and np.isnan(got["nis"]).all()
    np.testing.assert_array_equal(got["tick"], [0, 1, 0])
    leaves, m = decode_many(T, T["Diagnostics"], [a, b])
    assert m == 2 and ("nodes", "F") in leaves


def test_decoding_agrees_with_the_protobuf_runtime():
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(P.descriptor_set()).file:
        pool.Add(f)
    Estimate = message_factory.GetMessageClass(pool.FindMessageTypeByName("dcukf.Estimate"))
    x = rng.standard_normal((2, 3))
    Pm = np.stack([np.eye(3) * 2, np.eye(3)])
    raw = [
        encode(T, T["Estimate"], M.estimate(k, k / 10, [4, 7], x + k, Pm, [False, k == 2], truth=x[0]))
        for k in range(3)
    ]
    ours = decode_protobuf(raw, [0, 1, 2], "dcukf.Estimate", P.descriptor_set(), ESTIMATE, "test")
    for k, data in enumerate(raw):
        msg = Estimate.FromString(data)
        for i, node in enumerate(msg.nodes):
            assert node.id == ours["nodes"][k, i]
            assert [node.x.a, node.x.b, node.x.c] == list(ours["x"][k, i])
            assert [node.sigma.a, node.sigma.b, node.sigma.c] == list(ours["sigma"][k, i])
            assert list(node.P) == list(ours["P"][k, i].ravel())
            assert node.nees == ours["nees"][k, i] and node.diverged == ours["diverged"][k, i]
    np.testing.assert_array_equal(ours["sigma"][0, 0], np.sqrt([2.0, 2.0, 2.0]))
    np.testing.assert_allclose(ours["nees"][0], [0.0, 0.0 + np.sum((x[1] - x[0]) ** 2)])


def test_state_names_become_protobuf_identifiers():
    assert field_names(["th1", "der(x)", "body.pos[1]", "2x", "x", "x"]) == [
        "th1",
        "der_x_",
        "body_pos_1_",
        "_2x",
        "x",
        "x_2",
    ]
    assert [f.name for f in protocol(("der(x)", "v")).messages["State"].fields] == ["der_x_", "v"]
    with pytest.raises(LogError, match="at least one state"):
        protocol(())
