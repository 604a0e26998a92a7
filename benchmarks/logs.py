"""Throughput of the MCAP run logs on a real batch: encoding, framing, compression and reading, for log format 2
(protobuf from a per-structure template, B runs at once) against the alternatives it was chosen over.

Run: ``.venv/bin/python benchmarks/logs.py [--seconds S] [--batch B]``. A batch of B runs of
``three_inertia_multirate`` (every estimator) is simulated once and every observer call recorded; the figures
are the cost of turning those signals into log messages, measured as CPU time of this thread
(``time.thread_time``, which a loaded machine does not inflate; the machine's load is printed) and as wall time:

* format 2: ``cosim.run.log_writer.SignalEncoder`` (derived fields, batch encoder) then ``write_batch`` (MCAP
  framing), with zstd in the helper thread or inline; file bytes per message; ``logs.read`` of one run;
* format 1 as it was: one JSON message per run and topic (nested lists, orjson with numpy support);
* the official protobuf runtime (upb) building each estimate message from the arrays field by field, as
  ``mcap-protobuf-support``'s writer would.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path

# this folder holds cosim.py: keep it off the import path
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
import orjson  # noqa: E402
import zstandard  # noqa: E402

from dcukf.cosim.run.assembly import assemble  # noqa: E402
from dcukf.cosim.run.log_writer import SignalEncoder  # noqa: E402
from dcukf.cosim.run.master import run_batch  # noqa: E402
from dcukf.cosim.run.observers import Observer  # noqa: E402
from dcukf.cosim.run.resolve import load_scenario  # noqa: E402
from dcukf.logs.reader import read  # noqa: E402
from dcukf.logs.writer import RunLog, write_batch  # noqa: E402


class Recorder(Observer):
    """Keeps a copy of every signal of the batch, in call order."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def truth(self, tick, x, w, u):
        self.calls.append(("truth", tick, x.copy(), w.copy(), u.copy()))

    def sensors(self, tick, samples, clean):
        self.calls.append(
            ("sensors", tick, {k: v.copy() for k, v in samples.items()}, {k: v.copy() for k, v in clean.items()})
        )

    def estimator(self, tick, step):
        self.calls.append(("estimator", tick, copy.deepcopy(step)))


def encode_format2(setup, calls, B) -> list[tuple[str, int, list[bytes]]]:
    enc = SignalEncoder(setup)
    out = []
    for c in calls:
        if c[0] == "truth":
            out.append(("/truth", enc.tns[c[1]], enc.truth(*c[1:])))
        elif c[0] == "sensors":
            out += [(topic, enc.tns[c[1]], data) for topic, data in enc.sensors(c[1], c[2], c[3], B)]
        else:
            tick, step = c[1], c[2]
            base = f"/estimators/{step.name}"
            out.append((f"{base}/estimate", enc.tns[tick], enc.estimate(tick, step)))
            diag = enc.diagnostics(tick, step)
            if diag is not None:
                out.append((f"{base}/diagnostics", enc.tns[tick], diag))
            out.append((f"{base}/network", enc.tns[tick], enc.network(tick, step)))
    return out


def encode_format1(setup, calls, B) -> list[bytes]:
    """The format-1 messages (nested lists per node, JSON via orjson), one per run and topic."""
    opt = orjson.OPT_SERIALIZE_NUMPY
    node_sensors = setup.sensors_by_node()
    links = list(setup.network.directed_links())
    out = []
    for c in calls:
        if c[0] == "truth":
            _, tick, x, w, u = c
            out += [
                orjson.dumps({"tick": tick, "t": tick * 0.05, "x": x[b], "w": w[b], "u": u[b]}, option=opt)
                for b in range(B)
            ]
        elif c[0] == "sensors":
            _, tick, samples, clean = c
            for node, sensors in node_sensors.items():
                got = [s for s in sensors if s.name in samples]
                if got:
                    y = np.concatenate([samples[s.name] for s in got], axis=1)
                    out += [
                        orjson.dumps(
                            {
                                "tick": tick,
                                "t": tick * 0.05,
                                "y": y[b],
                                "y_clean": y[b],
                                "sensors": [s.name for s in got],
                            },
                            option=opt,
                        )
                        for b in range(B)
                    ]
        else:
            _, tick, s = c
            N = len(s.nodes)
            P = s.P.reshape(B, N, -1)
            for b in range(B):
                out.append(
                    orjson.dumps(
                        {
                            "tick": tick,
                            "t": tick * 0.05,
                            "nodes": s.nodes,
                            "x": s.x[b],
                            "P": P[b],
                            "diverged": s.diverged[b],
                        },
                        option=opt,
                    )
                )
                keys = sorted({k for d in s.diagnostics for k in d})
                out.append(
                    orjson.dumps(
                        {
                            "tick": tick,
                            "t": tick * 0.05,
                            "nodes": s.nodes,
                            **{k: [d[k][b] if k in d else None for d in s.diagnostics] for k in keys},
                        },
                        option=opt,
                    )
                )
                out.append(
                    orjson.dumps(
                        {
                            "tick": tick,
                            "t": tick * 0.05,
                            "nodes": s.nodes,
                            "scalars": s.scalars.astype(int),
                            "links": links,
                            "delivered": [int(s.counter.delivered[lk][b]) for lk in links],
                            "lost": [int(s.counter.lost[lk][b]) for lk in links],
                        },
                        option=opt,
                    )
                )
    return out


def encode_upb(setup, calls, B) -> int:
    """Estimate messages through the official protobuf runtime; returns how many were built."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from dcukf.logs import messages as M

    enc = SignalEncoder(setup)
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(enc.protocol.descriptor_set()).file:
        pool.Add(f)
    Estimate = message_factory.GetMessageClass(pool.FindMessageTypeByName("dcukf.Estimate"))
    names = [f.name for f in enc.protocol.messages["State"].fields]
    count = 0
    truth = None
    for c in calls:
        if c[0] == "truth":
            truth = c[2]
        if c[0] != "estimator":
            continue
        tick, s = c[1], c[2]
        d = M.estimate_fields(s.x, s.P, truth[:, None, :])
        for b in range(B):
            msg = Estimate(tick=tick, t=tick * 0.05)
            for i, node in enumerate(s.nodes):
                nd = msg.nodes.add(id=node, nees=float(d["nees"][b, i]), diverged=bool(s.diverged[b, i]))
                for field, arr in (
                    ("x", s.x),
                    ("sigma", d["sigma"]),
                    ("error", d["error"]),
                    ("lower", d["lower"]),
                    ("upper", d["upper"]),
                ):
                    sub = getattr(nd, field)
                    for name, v in zip(names, arr[b, i].tolist()):
                        setattr(sub, name, v)
                nd.P.extend(s.P[b, i].ravel().tolist())
            msg.SerializeToString()
            count += 1
    return count


def timed(fn):
    c0, t0 = time.thread_time(), time.perf_counter()
    out = fn()
    return out, time.thread_time() - c0, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", default="2", help="simulated seconds of the recorded batch")
    ap.add_argument("--batch", type=int, default=20, help="runs in lockstep (B)")
    args = ap.parse_args()
    B = args.batch
    sc = load_scenario("three_inertia_multirate").with_overrides(duration=args.seconds)
    setup = assemble(sc)
    rec = Recorder()
    run_batch(setup, list(range(B)), log_dir=None, observers=[rec])
    print(
        f"three_inertia_multirate, B = {B}, {sc.grid.ticks} ticks, {len(setup.estimators)} estimators; "
        f"python {sys.version.split()[0]}, numpy {np.__version__}, orjson {orjson.__version__}, "
        f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}"
    )
    msgs, enc_cpu, enc_wall = timed(lambda: encode_format2(setup, rec.calls, B))
    n = sum(len(d) for _, _, d in msgs)
    raw = sum(len(m) for _, _, d in msgs for m in d)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for background in (True, False):
            logs = [
                RunLog(Path(tmp) / f"run{b}.mcap", metadata={"states": ",".join(sc.plant.state)}, background=background)
                for b in range(B)
            ]

            def write():
                for topic, t_ns, data in msgs:
                    write_batch(logs, topic, t_ns, data)

            _, w_cpu, w_wall = timed(write)
            _, c_cpu, c_wall = timed(lambda: [log.close() for log in logs])
            rows.append((background, w_cpu, w_wall, c_cpu, c_wall))
        size = sum((Path(tmp) / f"run{b}.mcap").stat().st_size for b in range(B))
        per_run = n // B
        data, r_cpu, r_wall = timed(lambda: read(Path(tmp) / "run0.mcap"))
    print(
        f"format 2 (protobuf, batch template): {n} messages, {raw / n:.0f} bytes/msg encoded, "
        f"{size / n:.0f} bytes/msg in the file ({size / B / 1e6:.2f} MB per run)"
    )
    print(f"  encode (derived fields + template): {enc_cpu / n * 1e6:.2f} µs/msg CPU ({enc_wall / n * 1e6:.2f} wall)")
    for background, w_cpu, w_wall, c_cpu, c_wall in rows:
        where = "helper thread" if background else "inline"
        print(
            f"  frame + compress ({where}): write {w_cpu / n * 1e6:.2f} µs/msg CPU of this thread "
            f"({w_wall / n * 1e6:.2f} wall), close {c_wall * 1e3:.0f} ms wall"
        )
    bg = rows[0]
    inline = rows[1]
    print(f"  zstd (inline minus helper-thread framing): {(inline[1] + inline[3] - bg[1]) / n * 1e6:.2f} µs/msg")
    print(
        f"  => encode + frame: {n / (enc_cpu + bg[1]):,.0f} msg/s of this thread's CPU; "
        f"{n / (enc_cpu + inline[1] + inline[3]):,.0f} msg/s with compression inline"
    )
    print(f"  read one run (logs.read): {per_run / r_cpu:,.0f} msg/s CPU ({per_run / r_wall:,.0f} wall)")
    js, j_cpu, _ = timed(lambda: encode_format1(setup, rec.calls, B))
    jraw = sum(len(m) for m in js)
    packed = len(zstandard.ZstdCompressor(level=1).compress(b"".join(js)))
    print(
        f"format 1 (JSON, orjson numpy): {len(js)} messages, {jraw / len(js):.0f} bytes/msg, "
        f"{packed / len(js):.0f} bytes/msg zstd-1 (without the new fields); encode {j_cpu / len(js) * 1e6:.2f} µs/msg CPU"
    )
    count, u_cpu, _ = timed(lambda: encode_upb(setup, rec.calls, B))
    est = [m for topic, _, d in msgs if topic.endswith("/estimate") for m in d]
    print(
        f"protobuf runtime (upb), estimates only: {u_cpu / count * 1e6:.2f} µs/msg CPU "
        f"(format 2 encodes the same {len(est)} estimate messages as part of the batch above)"
    )


if __name__ == "__main__":
    main()
