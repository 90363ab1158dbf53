"""``auvmj run --live``: a real WebSocket client on the real server of a real run. It connects with
the Foxglove subprotocol, sees the three channels advertised with their schemas, and receives the
very messages (bytes and log times) that the run's MCAP log holds; a later subscriber of
``/auv/scene`` gets the scene again; pacing holds a run to real time; a port in use and Ctrl-C end
the way every error and interrupt does."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import socket
import struct
import threading
import time

import pytest
import websockets
from mcap.reader import make_reader

from auvmj.cli import main
from auvmj.live import FRAME_S, SUBPROTOCOL, LiveView
from auvmj.runlog import STATE_FIELDS, RunMessages, state_json_schema
from auvmj.runlog_read import read_run_log
from conftest import one_error_line, start_cli, wait_for

RUN = ("run", "--controller", "i_1st", "--mode", "realistic", "--duration", "1", "--amplitude-deg", "2")
STEPS = 101  # 1 s at 100 Hz, and the state at the end
SCHEMAS = {"/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
           "/auv/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
           "/auv/state": ("auvmj.PitchState", "json", "jsonschema")}


class StderrLines:
    """The child's stderr, read line by line on a thread as the child writes it."""

    def __init__(self, process) -> None:
        self.lines: list[str] = []
        self.thread = threading.Thread(target=lambda: self.lines.extend(iter(process.stderr.readline, "")),
                                       daemon=True)
        self.thread.start()
        self.process = process

    def wait_for(self, pattern: str) -> re.Match:
        """The first line that matches ``pattern`` (waits for the child to print it)."""
        found = []
        wait_for(lambda: found.extend(m for m in map(re.compile(pattern).search, list(self.lines)) if m) or found,
                 f"the child to print {pattern!r}", self.process)
        return found[0]

    def text(self) -> str:
        self.thread.join(timeout=120)
        return "".join(self.lines)


async def connect(url: str):
    ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, max_queue=None)
    assert ws.subprotocol == SUBPROTOCOL
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo"
    advertise = json.loads(await ws.recv())
    assert advertise["op"] == "advertise"
    return ws, {c["topic"]: c for c in advertise["channels"]}


async def subscribe(ws, channels, topics) -> dict[int, str]:
    """Subscribe to ``topics``; {subscription id: topic}."""
    subs = {i: topic for i, topic in enumerate(topics, start=1)}
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[topic]["id"]} for i, topic in subs.items()]}))
    return subs


async def receive(ws, subs, until) -> dict[str, list[tuple[int, bytes]]]:
    """Binary message frames (opcode 1: subscription id u32, log time u64, payload) by topic, until
    ``until(received)``; control messages (JSON text) are skipped."""
    got: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in subs.values()}
    while not until(got):
        frame = await asyncio.wait_for(ws.recv(), 120)
        if isinstance(frame, bytes) and frame[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            got[subs[sub]].append((log_time, frame[13:]))
    return got


def logged_messages(path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def live_run(tmp_path, args, session):
    """``auvmj run ARGS --live --port 0 --wait-for-client`` with ``session(url, process, stderr)`` (a
    coroutine: the client side) run against it; (its result, exit status, stdout, stderr)."""
    p = start_cli(*args, "--live", "--port", "0", "--wait-for-client", cwd=tmp_path)
    try:
        stderr = StderrLines(p)
        url = stderr.wait_for(r"live view on (ws://\S+),").group(1)
        result = asyncio.run(session(url, p, stderr))
        out = p.stdout.read()
        p.wait(timeout=120)
        return result, p.returncode, out, stderr.text()
    finally:
        if p.poll() is None:
            p.kill()


def test_a_client_sees_the_channels_and_receives_the_logged_messages(tmp_path):
    async def session(url, p, stderr):
        stderr.wait_for(r"live view on ws://127\.0\.0\.1:\d+, as fast as it goes")
        stderr.wait_for("waiting for a client to subscribe to /auv/state")
        ws, channels = await connect(url)
        for topic, (name, encoding, schema_encoding) in SCHEMAS.items():
            c = channels[topic]
            assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == (name, encoding, schema_encoding)
        assert json.loads(channels["/auv/state"]["schema"]) == state_json_schema()
        subs = await subscribe(ws, channels, list(SCHEMAS))
        got = await receive(ws, subs, lambda g: len(g["/auv/state"]) >= STEPS and len(g["/tf"]) >= STEPS)
        # a new subscriber once the run is over gets the scene again (the run waits for the first client)
        late, late_channels = await connect(url)
        late_subs = await subscribe(late, late_channels, ["/auv/scene"])
        again = await receive(late, late_subs, lambda g: g["/auv/scene"])
        await late.close()
        await ws.close()
        return got, again

    (got, again), status, _, err = live_run(tmp_path, (*RUN, "--log", "run.mcap", "--realtime", "0"), session)
    assert status == 0, err
    logged = logged_messages(tmp_path / "run.mcap")
    # the same messages, byte for byte and at the same log times, as the log holds
    assert got["/auv/state"] == logged["/auv/state"] and len(logged["/auv/state"]) == STEPS
    assert got["/tf"] == logged["/tf"]
    assert got["/auv/scene"][0][1] == again["/auv/scene"][0][1] == logged["/auv/scene"][0][1]
    # and the values equal the log's as auvmj reads it back
    log = read_run_log(tmp_path / "run.mcap")
    states = [json.loads(payload) for _, payload in got["/auv/state"]]
    for name in STATE_FIELDS:
        assert [s[name] for s in states] == log.signal(name).tolist(), name
    assert [t for t, _ in got["/auv/state"]] == log.time_ns.tolist()
    assert max(s["theta"] for s in states) > 0.01  # a 2 deg step in 1 s: the hull moved


def test_the_live_view_alone_streams_without_a_log(tmp_path):
    async def session(url, p, stderr):
        ws, channels = await connect(url)
        subs = await subscribe(ws, channels, ["/auv/state", "/auv/scene"])
        got = await receive(ws, subs, lambda g: len(g["/auv/state"]) >= STEPS and g["/auv/scene"])
        await ws.close()
        return got

    got, status, out, err = live_run(tmp_path, (*RUN, "--realtime", "0", "--json"), session)
    assert status == 0, err
    assert json.loads(out)["log"] is None and list(tmp_path.iterdir()) == []
    times = [t for t, _ in got["/auv/state"]]
    assert times == [k * 10_000_000 for k in range(STEPS)]  # every control step, on the 100 Hz grid


def test_pacing_holds_the_run_to_real_time(realistic):
    import mujoco

    from auvmj.sim.episode import log_geometry

    geometry = log_geometry(realistic.vehicle, mujoco.MjModel.from_xml_string(realistic.xml))
    with LiveView(port=0, realtime=2.0) as live, RunMessages(geometry) as messages:
        live.attach(messages)
        start = time.monotonic()
        for k in range(61):  # 0.6 s of simulated time at 100 Hz, at 2 x real time: 0.3 s at least
            messages.log_step(k * 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            live.pace(k * 0.01)
        elapsed = time.monotonic() - start
        assert elapsed >= 0.3 - FRAME_S  # a lower bound only: a loaded machine is slower, never faster
        assert messages.steps == 61


def test_a_port_in_use_is_one_error_line(capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["run", "--controller", "pd", "--duration", "1", "--live", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    one_error_line(err, "run")
    assert f"--port {port}" in err and "in use" in err


@pytest.mark.parametrize(("args", "expected"), [
    (("--port", "8000"), "--port applies to the live view: add --live"),
    (("--realtime", "2", "--wait-for-client"), "--realtime, --wait-for-client apply to the live view: add --live"),
    (("--live", "--realtime", "-1"), "--realtime must be a finite factor >= 0"),
    (("--live", "--port", "70000"), "--port must be a TCP port in 0..65535"),
])
def test_bad_live_flags_are_one_error_line(capsys, args, expected):
    assert main(["run", "--controller", "pd", "--duration", "1", *args]) == 2
    err = capsys.readouterr().err
    one_error_line(err, "run")
    assert expected in err


def test_ctrl_c_while_waiting_for_a_client_stops_cleanly(tmp_path):
    p = start_cli(*RUN, "--log", "run.mcap", "--live", "--port", "0", "--wait-for-client", cwd=tmp_path)
    try:  # a failing wait must not leave the server running
        stderr = StderrLines(p)
        port = int(stderr.wait_for(r"live view on ws://127\.0\.0\.1:(\d+)").group(1))
        stderr.wait_for("waiting for a client")
        os.kill(p.pid, signal.SIGINT)
        p.wait(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    err = stderr.text()
    assert p.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "auvmj run: interrupted"
    assert list(tmp_path.iterdir()) == []  # as every interrupted run: no log, no temporary file
    with socket.socket() as again:  # the server is gone: its port can be bound again
        again.bind(("127.0.0.1", port))


def interrupt_with_a_client(tmp_path, args, when: str | None):
    """Run with a client subscribed to /auv/state, SIGINT once stderr shows ``when`` (or, for None,
    once the client has received a message); (exit status, stderr)."""
    async def session(url, p, stderr):
        ws, channels = await connect(url)
        subs = await subscribe(ws, channels, ["/auv/state"])
        await receive(ws, subs, lambda g: g["/auv/state"])
        if when is not None:
            await asyncio.to_thread(stderr.wait_for, when)
        os.kill(p.pid, signal.SIGINT)
        await asyncio.to_thread(p.wait, 120)
        await ws.close()

    _, status, _, err = live_run(tmp_path, (*args, "--log", "run.mcap"), session)
    return status, err


def test_ctrl_c_during_a_paced_run_stops_it_as_every_interrupted_run(tmp_path):
    status, err = interrupt_with_a_client(tmp_path, ("run", "--controller", "pd", "--duration", "600"), None)
    assert status == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "auvmj run: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_after_the_run_while_serving_a_viewer_is_no_failure(tmp_path):
    status, err = interrupt_with_a_client(tmp_path, (*RUN, "--realtime", "0"), "serving it until the viewer disconnects")
    assert status == 0, err
    assert read_run_log(tmp_path / "run.mcap").status == "complete"
