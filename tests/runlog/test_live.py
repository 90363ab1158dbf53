"""``auvmj run --live``: a real WebSocket client on the real server of a real run. It connects with
the Foxglove subprotocol, sees the four channels advertised with their schemas, and receives the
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
from conftest import one_error_line, start_cli, wait_for
from mcap.reader import make_reader

from auvmj.cli import main
from auvmj.runlog.format import STATE_FIELDS, state_json_schema
from auvmj.runlog.live import FRAME_S, SCENE_EVERY_S, SUBPROTOCOL, SUBSCRIPTIONS_SETTLE_S, LiveView
from auvmj.runlog.read import read_run_log
from auvmj.runlog.write import RunMessages

RUN = ("run", "--controller", "i_1st", "--mode", "realistic", "--duration", "1", "--amplitude-deg", "2")
STEPS = 101  # 1 s at 100 Hz, and the state at the end
SCHEMAS = {"/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
           "/auv/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
           "/auv/state": ("auvmj.PitchState", "json", "jsonschema"),
           "/auv/trail": ("foxglove.SceneUpdate", "protobuf", "protobuf")}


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


async def connect(url: str, *, with_info: bool = False):
    """(the connection, {topic: advertised channel}) and, ``with_info``, the serverInfo message."""
    ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, max_queue=None)
    assert ws.subprotocol == SUBPROTOCOL
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo"
    advertise = json.loads(await ws.recv())
    assert advertise["op"] == "advertise"
    channels = {c["topic"]: c for c in advertise["channels"]}
    return (ws, channels, info) if with_info else (ws, channels)


async def subscribe(ws, channels, topics) -> dict[int, str]:
    """Subscribe to ``topics``, and to the other channels too, as a viewer's whole layout does, so that
    a waiting run starts at once (not SUBSCRIPTIONS_SETTLE_S after); {subscription id: topic} of
    ``topics`` only (:func:`receive` skips the others' messages)."""
    subs = {i: topic for i, topic in enumerate(topics, start=1)}
    rest = {100 + i: topic for i, topic in enumerate(sorted(set(channels) - set(topics)))}
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[topic]["id"]} for i, topic in {**subs, **rest}.items()]}))
    return subs


async def receive(ws, subs, until, clock: list[int] | None = None) -> dict[str, list[tuple[int, bytes]]]:
    """Binary message frames (opcode 1: subscription id u32, log time u64, payload) by topic, until
    ``until(received)``; the server's time messages (opcode 2: u64 ns) go to ``clock`` if given;
    control messages (JSON text) are skipped."""
    got: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in subs.values()}
    while not until(got):
        frame = await asyncio.wait_for(ws.recv(), 120)
        if isinstance(frame, bytes) and frame[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            if sub in subs:
                got[subs[sub]].append((log_time, frame[13:]))
        elif isinstance(frame, bytes) and frame[0] == 2 and clock is not None:
            clock.append(struct.unpack_from("<Q", frame, 1)[0])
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
        stderr.wait_for("waiting for a client to subscribe")
        ws, channels = await connect(url)
        for topic, (name, encoding, schema_encoding) in SCHEMAS.items():
            c = channels[topic]
            assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == (name, encoding, schema_encoding)
        assert json.loads(channels["/auv/state"]["schema"]) == state_json_schema()
        subs = await subscribe(ws, channels, list(SCHEMAS))
        got = await receive(ws, subs, lambda g: len(g["/auv/state"]) >= STEPS and len(g["/tf"]) >= STEPS
                            and len(g["/auv/trail"]) >= 3)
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
    assert got["/auv/trail"] == logged["/auv/trail"] and len(logged["/auv/trail"]) == 3  # t = 0, 0.5 and 1 s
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


def test_the_stream_carries_the_simulated_clock(tmp_path):
    """A viewer stamps each live message with the server's clock if the server publishes one (the
    "time" capability, opcode-2 time messages), and with its own wall clock if not (Foxglove Studio
    and Lichtblick alike): the stream publishes the simulated time, so a viewer's plots run on
    simulated seconds from 0 as they do on the log, not on the seconds since it connected (which
    start late by the run's start-up, and stretch with --realtime)."""
    async def session(url, p, stderr):
        ws, channels, info = await connect(url, with_info=True)
        assert "time" in info["capabilities"]
        subs = await subscribe(ws, channels, ["/auv/state"])
        clock: list[int] = []
        end = STEPS - 1  # the clock reaches the last step's time once the run is over
        got = await receive(ws, subs, lambda g: len(g["/auv/state"]) >= STEPS and clock
                            and clock[-1] == g["/auv/state"][end][0], clock)
        late, late_channels = await connect(url)  # a viewer that comes after the run gets the clock too
        late_clock: list[int] = []
        await receive(late, await subscribe(late, late_channels, ["/auv/scene"]),
                      lambda g: g["/auv/scene"] and late_clock, late_clock)
        await late.close()
        await ws.close()
        return got, clock, late_clock

    (got, clock, late_clock), status, _, err = live_run(tmp_path, (*RUN, "--realtime", "0"), session)
    assert status == 0, err
    times = [t for t, _ in got["/auv/state"]]
    assert clock[0] == 0 and clock[-1] == times[-1] == 1_000_000_000
    assert clock == sorted(clock) and set(clock) <= set(times)  # each the time of a message it precedes
    assert late_clock[-1] == times[-1]


def test_the_scene_comes_again_once_the_clock_has_started(tmp_path):
    """Foxglove Studio 1.48's 3D panel drops what it drew in a first frame at time 0 (the seek it
    handles when its time first changes), and its first frame is at 0 whenever the scene comes
    before the clock has moved past 0 (the SDK's time messages and data do not keep their order):
    so during the run the scene is sent again every SCENE_EVERY_S of wall time, and a viewer
    subscribed from the start gets one after the clock has started."""
    async def session(url, p, stderr):
        ws, channels = await connect(url)
        subs = await subscribe(ws, channels, ["/auv/scene", "/auv/state"])
        order: list[tuple[str, int, bytes]] = []  # (topic or "time", ns, payload) as they come
        while sum(topic == "/auv/state" for topic, _, _ in order) < steps:
            frame = await asyncio.wait_for(ws.recv(), 120)
            if isinstance(frame, bytes) and frame[0] == 1:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                if sub in subs:
                    order.append((subs[sub], log_time, frame[13:]))
            elif isinstance(frame, bytes) and frame[0] == 2:
                order.append(("time", struct.unpack_from("<Q", frame, 1)[0], b""))
        await ws.close()
        return order

    duration = 2 * SCENE_EVERY_S  # paced at real time: at least this long on the wall clock
    steps = round(duration * 100) + 1
    run = ("run", "--controller", "i_1st", "--mode", "realistic", "--duration", str(duration))
    order, status, _, err = live_run(tmp_path, run, session)
    assert status == 0, err
    scenes = [k for k, (topic, _, _) in enumerate(order) if topic == "/auv/scene"]
    started = next(k for k, (topic, ns, _) in enumerate(order) if topic == "time" and ns > 0)
    assert scenes and scenes[-1] > started  # a scene after the clock has moved past 0
    assert len({order[k][2] for k in scenes}) == 1  # the same scene each time


def test_a_viewer_without_the_sdk_subprotocol_is_told_once_why_it_cannot_connect(tmp_path):
    """foxglove-sdk's server accepts only the subprotocol foxglove.sdk.v1; Foxglove Studio 1.x and
    Lichtblick before 1.22.1 offer only foxglove.websocket.v1, are refused, and retry every few
    seconds: one line says why (not one SDK "handshake failed" line per retry)."""
    async def session(url, p, stderr):
        for _ in range(3):
            with pytest.raises(websockets.InvalidStatus):
                await websockets.connect(url, subprotocols=["foxglove.websocket.v1"])
        ws, channels = await connect(url)  # a viewer that speaks it still gets the run
        got = await receive(ws, await subscribe(ws, channels, ["/auv/state"]), lambda g: len(g["/auv/state"]) >= STEPS)
        await ws.close()
        return got

    got, status, _, err = live_run(tmp_path, (*RUN, "--realtime", "0"), session)
    assert status == 0, err
    assert len(got["/auv/state"]) == STEPS
    refused = [line for line in err.splitlines() if "refused a client" in line]
    assert len(refused) == 1, err
    assert refused[0].startswith("auvmj run: warning: live view: refused a client at "), err  # auvmj's voice
    assert "foxglove.sdk.v1" in refused[0] and "Lichtblick 1.22.1" in refused[0]
    assert "handshake failed" not in err.replace(refused[0], ""), err
    assert "ERROR:" not in err and "foxglove.websocket.server" not in err, err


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
    (("--wait-for-client", "5"), "--wait-for-client applies to the live view: add --live"),
    (("--live", "--wait-for-client", "0"), "--wait-for-client must be a number of seconds > 0"),
    (("--live", "--wait-for-client", "inf"), "--wait-for-client must be a number of seconds > 0"),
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


def test_a_viewer_that_subscribes_channel_by_channel_gets_every_message_from_t_0(tmp_path):
    """A viewer subscribes each channel as its panel opens, a message each (Foxglove: the plot's
    /auv/state, then the 3D panel's /tf): --wait-for-client waits for the subscriptions, not for the
    first, so every message of each channel subscribed when the run starts arrives, from the log's
    t = 0 (was 1,863 of 2,001 /tf, the plots starting at 0.99 s and the 1 s step drawn at 0.01 s; then,
    waiting 0.5 s for the next panel, Lichtblick's 3D panel 4.5 s after its plots lost /tf's first 3.77 s).
    Here the 3D panel comes 1 s after the plot: more than the 0.5 s that was waited, less than now."""
    async def session(url, p, stderr):
        ws, channels = await connect(url)
        def one(sub_id: int, topic: str) -> str:
            return json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channels[topic]["id"]}]})

        await ws.send(one(1, "/auv/state"))
        await asyncio.sleep(1.0)  # the next panel (the 3D panel's two channels, one message each)
        await ws.send(one(2, "/tf"))
        await ws.send(one(3, "/auv/scene"))
        got = await receive(ws, {1: "/auv/state", 2: "/tf", 3: "/auv/scene"},
                            lambda g: len(g["/auv/state"]) >= STEPS and len(g["/tf"]) >= STEPS)
        await ws.close()
        return got

    got, status, _, err = live_run(tmp_path, (*RUN, "--log", "run.mcap", "--realtime", "0"), session)
    assert status == 0, err
    logged = logged_messages(tmp_path / "run.mcap")
    assert got["/tf"] == logged["/tf"] and got["/auv/state"] == logged["/auv/state"]  # all, the same bytes
    assert got["/tf"][0][0] == got["/auv/state"][0][0] == 0  # the log's time origin


def test_wait_for_client_with_a_limit_is_one_error_line_when_no_client_comes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    started = time.monotonic()
    assert main([*RUN, "--live", "--port", "0", "--wait-for-client", "0.3", "--log", "run.mcap"]) == 2
    assert time.monotonic() - started < 60
    lines = capsys.readouterr().err.strip().splitlines()
    assert re.fullmatch(r"auvmj run: error: --wait-for-client 0\.3: no client subscribed within 0\.3 s at "
                        r"ws://127\.0\.0\.1:\d+", lines[-1]), lines
    assert lines[-2] == "auvmj run: waiting for a client to subscribe (at most 0.3 s; Ctrl-C stops)"
    assert "Traceback" not in "\n".join(lines) and list(tmp_path.iterdir()) == []  # no log begun


def test_a_client_that_resets_its_connection_is_not_an_error_line(tmp_path):
    """A viewer closed without a closing handshake (TCP reset): foxglove-sdk logs "ERROR:
    ...Connection reset by peer"; that is no fault of the run, and nothing is printed for it."""
    async def session(url, p, stderr):
        ws, channels = await connect(url)
        await receive(ws, await subscribe(ws, channels, ["/auv/state"]), lambda g: len(g["/auv/state"]) >= 5)
        sock = ws.transport.get_extra_info("socket")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # close = RST
        ws.transport.abort()

    _, status, _, err = live_run(tmp_path, ("run", "--controller", "pd", "--duration", "0.5"), session)
    assert status == 0, err
    assert "ERROR" not in err and "reset" not in err.lower() and "foxglove.websocket." not in err, err


def test_a_viewer_of_some_channels_starts_the_run_once_its_subscriptions_settle():
    """A viewer that subscribes some of the channels (a layout of plots only) starts the run once it
    has subscribed nothing more for the settling time, counted from its last subscription; one that
    has all three starts it at once. The real server and a real client, in this process, with a
    short settling time (the default is SUBSCRIPTIONS_SETTLE_S)."""
    assert SUBSCRIPTIONS_SETTLE_S >= 4.5  # Lichtblick's 3D panel came 4.5 s after its plots on a loaded machine
    settle = 0.4  # s

    def started_after(sends) -> tuple[float, float]:
        """(s from the first subscription to the run's start, s from the last) for ``sends``: a list of
        (delay before it (s), topic), sent one message each, on a view that waits for a client."""
        with LiveView(port=0, realtime=0, wait_for_client=True, settle_s=settle) as view:
            started: list[float] = []
            waiter = threading.Thread(target=lambda: (view.wait_for_subscriber(), started.append(time.monotonic())))
            waiter.start()

            async def client() -> list[float]:
                ws, channels = await connect(view.url)
                sent = []
                for i, (delay, topic) in enumerate(sends):
                    await asyncio.sleep(delay)
                    sent.append(time.monotonic())
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": channels[topic]["id"]}]}))
                await asyncio.to_thread(waiter.join, 10)
                await ws.close()
                return sent

            sent = asyncio.run(client())
            assert started, "the run did not start"
            return started[0] - sent[0], started[0] - sent[-1]

    # plots only: /auv/state, then nothing: the run starts the settling time after it
    first, last = started_after([(0, "/auv/state")])
    assert settle <= last < settle + 2.0
    # a second panel within the settling time: the wait starts again from it
    first, last = started_after([(0, "/auv/state"), (0.6 * settle, "/tf")])
    assert last >= settle and first >= 1.6 * settle
    # all three channels: at once, however long the settling time
    first, last = started_after([(0, "/auv/state"), (0, "/tf"), (0, "/auv/scene")])
    assert last < settle
