"""The live view: ``dcukf run --live`` serves the running batch over Foxglove's WebSocket protocol. A plain
WebSocket client (``websockets``, subprotocol ``foxglove.sdk.v1``) subscribes to every advertised channel,
receives messages on each, and one value is checked against the file log of the same run. Without
``--live`` nothing of foxglove-sdk is imported."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from dcukf.logs import read
from dcukf.logs.reader import decode_protobuf
from dcukf.logs.schemas import ESTIMATE

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _watch(port: int, proc: subprocess.Popen, limit: float = 120.0, subprotocol: str = "foxglove.sdk.v1"):
    """Connect speaking ``subprotocol``, subscribe to every advertised channel, collect (log time, payload)
    per topic until the server goes away."""
    deadline = time.monotonic() + limit
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol], max_size=None)
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the live server never came up: {proc.stderr.read()}")
            await asyncio.sleep(0.1)
    channels: dict[int, dict] = {}
    subs: dict[int, int] = {}
    got: dict[str, list[tuple[int, bytes]]] = {}
    async with ws:
        assert ws.subprotocol == subprotocol
        while time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(ws.recv(), 10)
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in channels]
                    for c in new:
                        channels[c["id"]] = c
                        subs[len(subs) + 1] = c["id"]
                    mine = [{"id": s, "channelId": c} for s, c in subs.items() if c in {n["id"] for n in new}]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": mine}))
            else:
                opcode, sub, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 1
                got.setdefault(channels[subs[sub]]["topic"], []).append((log_time, bytes(frame[13:])))
    return channels, got


def _live_session(out, *extra: str, subprotocol: str = "foxglove.sdk.v1", duration: str = "1"):
    port = _free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dcukf.commands.cli",
            "run",
            "wac_single_rate",
            "--runs",
            "2",
            "--duration",
            duration,
            "--out",
            str(out),
            "--live",
            str(port),
            "--live-wait",
            "60",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        channels, got = asyncio.run(_watch(port, proc, subprotocol=subprotocol))
        assert proc.wait(120) == 0, proc.stderr.read()
    finally:
        proc.kill()
    return channels, got


def test_live_view_serves_every_channel_and_matches_the_file_log(tmp_path):
    out = tmp_path / "out"
    channels, got = _live_session(out)
    if not got:  # a heavily loaded machine can miss the whole short run once (seen at load 6 on 2 cores)
        out = tmp_path / "again"
        channels, got = _live_session(out)
    log = read(out / "logs" / "run0000.mcap")
    topics = {c["topic"] for c in channels.values()}
    # the same channels as the file, and /events (which says which run is shown; the file has it when
    # something happened)
    assert topics == set(log.topics) | {"/events"}
    assert set(got) == topics and all(got.values())  # a message on every channel
    assert "live view: run 0" in json.loads(got["/events"][0][1])["text"]
    for c in channels.values():
        if c["topic"] == "/events":
            assert c["schemaName"] == "dcukf.Event" and c["encoding"] == "json"
            continue
        assert c["schemaName"] == log.channels[c["topic"]].schema  # and the same schemas
        assert c["encoding"] == log.channels[c["topic"]].message_encoding
    est = next(c for c in channels.values() if c["topic"] == "/estimators/info_diffusion_im/estimate")
    import base64

    live = decode_protobuf(
        [p for _, p in got[est["topic"]]],
        [t for t, _ in got[est["topic"]]],
        "dcukf.Estimate",
        base64.b64decode(est["schema"]),
        ESTIMATE,
        "live",
    )
    file_est = log.topics["/estimators/info_diffusion_im/estimate"]
    assert live["x"].shape == file_est["x"].shape
    assert live["x"][5, 1, 0] == file_est["x"][5, 1, 0]  # run 0, tick 5, the second node, x1
    np.testing.assert_array_equal(live["nees"], file_est["nees"])  # and everything else of run 0
    times = [t for t, _ in got["/truth"]]
    np.testing.assert_array_equal(times, log.topics["/truth"]["log_time"])


def test_without_live_foxglove_is_not_imported(tmp_path):
    code = (
        "import sys; from dcukf.commands.cli import main; "
        f"rc = main(['run', 'wac_single_rate', '--runs', '1', '--duration', '0.5', '--out', r'{tmp_path}']); "
        "assert rc == 0, rc; bad = [m for m in sys.modules if m.split('.')[0] in ('foxglove', 'websockets')]; "
        "assert not bad, bad"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "layout.json").is_file()
    assert "MB per run" in done.stdout


def test_live_refuses_worker_processes(tmp_path):
    from dcukf.commands.cli import main

    assert (
        main(
            [
                "run",
                "wac_single_rate",
                "--runs",
                "1",
                "--duration",
                "0.5",
                "--out",
                str(tmp_path),
                "--live",
                "0",
                "--workers",
                "2",
            ]
        )
        == 2
    )


def _file_messages(path):
    """topic -> [(log time, payload bytes)] of an MCAP file, as written."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return out


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_live_view_sends_exactly_the_file_at_its_log_level_to_either_subprotocol(tmp_path, subprotocol):
    """At ``--log estimates/5`` the file has no diagnostics and every 5th tick: a client of either subprotocol
    gets exactly the file's channels and, on each, exactly its messages (the same bytes at the same log
    times), plus the /events line naming the run shown."""
    out = tmp_path / "out"
    channels, got = _live_session(out, "--log", "estimates/5", subprotocol=subprotocol, duration="2")
    if not got:  # a heavily loaded machine can miss the whole short run once
        out = tmp_path / "again"
        channels, got = _live_session(out, "--log", "estimates/5", subprotocol=subprotocol, duration="2")
    path = out / "logs" / "run0000.mcap"
    file_msgs = _file_messages(path)
    log = read(path, topics=())
    assert {c["topic"] for c in channels.values()} == set(log.channels) | {"/events"}
    assert not any(t.endswith("/diagnostics") for t in got)
    assert got["/truth"] and [t for t, _ in got["/truth"]] == [n * 500_000_000 for n in range(5)]  # ticks 0, 5, .., 20
    for topic, messages in file_msgs.items():
        if topic != "/events":
            assert got[topic] == messages, topic
    assert set(got) - set(file_msgs) <= {"/events"}
