"""The live view: a run's messages streamed to Foxglove or Lichtblick over WebSocket as it runs.

``auvmj run --live`` starts foxglove-sdk's WebSocket server (subprotocol ``foxglove.sdk.v1``) on
its own :class:`foxglove.Context`, with the run log's four channels (``/tf``, ``/auv/scene``,
``/auv/state``, ``/auv/trail``, :class:`auvmj.runlog.RunChannels`), advertised from the start. The run's
:class:`~auvmj.runlog.RunMessages` (the log writer's, or one without a file) encodes each block of
control steps once and logs the same bytes on the log's channels and on these, so the stream and
the log carry the same messages. The server has a context of its own because the SDK cannot send a
message to one WebSocket client of a shared context (its ``sink_id`` is not the client's id), and
``/auv/scene``, logged once at t = 0 in the file, is sent again whenever a client subscribes to it
and every :data:`SCENE_EVERY_S` of wall time during the run (on the live context only, so the file
never gets a second copy; each copy redraws the same two entities): Foxglove Studio 1.48's 3D panel
drops what it drew in a first frame at time 0, which is where a scene that comes before the clock
has moved lands, and any viewer that clears its scene gets it back within a second.

The clock: a viewer stamps each live message with the server's time if the server publishes one
(the ``time`` capability) and with its own wall clock if not (Foxglove Studio's and Lichtblick's
WebSocket player alike; the log time in each message frame is not used), so the server publishes
the simulated time: before each block of messages, the time of its first message; when a client
subscribes, and after the run, the time so far. Plots then run on simulated seconds from 0, as on
the log, at any ``realtime``. The SDK sends time messages on a queue of their own beside the
messages', so a message may also be stamped with the time of the block after its own: the stamps
are right to within about a block (a frame, :data:`FRAME_S` x ``realtime`` of simulated time, more
when the run falls behind; -120 to +30 ms measured in Foxglove Studio at real time on a loaded
2-core machine).

Pacing: the run is held back to ``realtime`` x real time (1: as it would happen; 0: as fast as it
goes). The loop calls :meth:`LiveView.pace` after each control step; once the simulation is more
than :data:`FRAME_S` ahead of the wall clock it sleeps until it is not and sends what it has, so
messages go out in frames of about 1/60 s. Behind real time (or at 0) a frame goes out every
:data:`FRAME_S` of wall time. Each client's queue holds :data:`BACKLOG_MESSAGES` messages; a client
slower than that loses the oldest (a fast run at ``realtime 0`` can do this).

``wait_for_client``: before the run, wait for a client's subscriptions, so that every message of
every channel a client has subscribed when the run starts reaches it, from the log's t = 0 (a
viewer's plots then start at 0 and draw the step where the log has it). A viewer subscribes channel
by channel as its panels open (a message each), so the run starts once a client has subscribed to
``/tf``, ``/auv/scene`` and ``/auv/state`` (not ``/auv/trail``, whose every message holds the whole
path), or once :data:`SUBSCRIPTIONS_SETTLE_S` of wall time has passed since the last subscription of
any client; with a time limit (``wait_for_client`` a number of seconds) no subscription by then is
an :class:`~auvmj.errors.AuvmjError` (exit 2, one line). After the run, keep serving until every
client has unsubscribed or gone (the server drops what it has not sent when it stops), so a client
misses nothing. Ctrl-C stops either wait.

The SDK's own log records (which would print as ``ERROR:foxglove.websocket.server:...``) go through
:class:`_SdkLog` while the view runs: a refused client once, as auvmj's one-line warning; a client
that went away without a closing handshake (``Connection reset by peer``) not at all (a viewer closed
or reconnecting is no fault of the run); any other record at WARNING or above as a one-line warning.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
import warnings

from auvmj.errors import AuvmjError, AuvmjWarning, InputError
from auvmj.runlog.format import TOPIC_SCENE, TOPIC_STATE, TOPIC_TF
from auvmj.runlog.write import RunChannels, RunMessages

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
SUBPROTOCOL = "foxglove.sdk.v1"
FRAME_S = 1 / 60  # the stream goes out in frames of about this much wall time
SCENE_EVERY_S = 1.0  # during the run the scene goes out again after this much wall time
BACKLOG_MESSAGES = 1 << 16  # per client: 2 messages per control step, 32768 steps
# wall time (s) after a client's last subscription before the run starts without all three channels:
# Lichtblick 1.28.1 in headless Chromium on a loaded 2-core machine subscribed the 3D panel's /tf and
# /auv/scene 4.5 s after the plots' /auv/state (at 0.5 s here, /tf lost its first 3.77 s: 1,624 of 2,001)
SUBSCRIPTIONS_SETTLE_S = 5.0
# The channels whose every message a viewer must get: /auv/trail is not one (each of its messages holds the
# whole path so far, so a late subscriber loses nothing), and a layout without it starts the run at once too.
TOPICS = (TOPIC_TF, TOPIC_SCENE, TOPIC_STATE)
_POLL_S = 0.1  # how often a wait looks up from its condition (Ctrl-C is handled between looks)
_SDK_LOG = "foxglove"  # the SDK's loggers: foxglove.websocket.server, foxglove.websocket.connected_client.poller, ...
_HANDSHAKE_FAILED = re.compile(r"Dropping client (\S+): handshake failed")
# a client gone without a closing handshake (a viewer closed, a tab reloaded, a reconnect): tungstenite's
# and the OS's words for it, as foxglove-sdk 0.x logs them ("IO error: Connection reset by peer (os error 104)")
_CLIENT_GONE = re.compile(r"Connection reset|Broken pipe|without closing handshake|Connection closed", re.IGNORECASE)


def check_realtime(factor: float, flag: str = "--realtime") -> float:
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor >= 0.0):
        raise InputError(f"{flag} must be a finite factor >= 0 (1: real time, 0: as fast as it goes), got {factor!r}")
    return float(factor)


def check_port(port: int, flag: str = "--port") -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"{flag} must be a TCP port in 0..65535 (0: any free one), got {port!r}")
    return port


def url(host: str, port: int) -> str:
    """Where a viewer connects: ``ws://host:port`` (an IPv6 address in brackets)."""
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


def check_wait(seconds, flag: str = "--wait-for-client") -> float | None:
    """A time limit on waiting for a client: None (no limit) or seconds > 0."""
    if seconds is None:
        return None
    number = isinstance(seconds, (int, float)) and not isinstance(seconds, bool)
    if not (number and math.isfinite(seconds) and seconds > 0):
        raise InputError(f"{flag} must be a number of seconds > 0 (or no value: wait without a limit), got {seconds!r}")
    return float(seconds)


class _SdkLog(logging.Handler):
    """foxglove-sdk's log records while a view runs, said the way auvmj says things (see the module
    docstring). The SDK's server logs "Dropping client ADDRESS: handshake failed" for every client that
    does not offer its subprotocol, and viewers retry every few seconds: the first becomes one line
    that says why and which viewers connect, the rest are dropped."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.told = False

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        refused = _HANDSHAKE_FAILED.search(text)
        if refused is not None:
            if self.told:
                return
            self.told = True
            text = (f"live view: refused a client at {refused.group(1)} (WebSocket handshake failed): this server "
                    f"speaks only the subprotocol {SUBPROTOCOL}, which Lichtblick 1.22.1 or later and the Foxglove "
                    "app offer; Foxglove Studio 1.x and older Lichtblick offer only foxglove.websocket.v1 and cannot "
                    "connect (further refusals are not shown)")
        elif _CLIENT_GONE.search(text) or record.levelno < logging.WARNING:
            return
        else:
            text = f"live view: {' '.join(text.split())}"
        warnings.warn(text, AuvmjWarning, stacklevel=2)


class _Listener:
    """The server's callbacks (on the server's thread): who is subscribed to ``/auv/state``, the clock
    for every new subscriber, and the scene for every new subscriber of ``/auv/scene``."""

    def __init__(self, view: LiveView) -> None:
        self.view = view

    def on_subscribe(self, client, channel) -> None:
        view = self.view
        view._tick()  # the clock so far, before the new subscriber's first message
        with view._changed:
            view._subscriptions.setdefault(client.id, set()).add(channel.topic)
            view._last_subscribed = time.monotonic()
            view._changed.notify_all()
        if channel.topic == TOPIC_SCENE:
            view._send_scene()

    def on_unsubscribe(self, client, channel) -> None:  # also called when a client goes away
        view = self.view
        with view._changed:
            topics = view._subscriptions.get(client.id, set())
            topics.discard(channel.topic)
            if not topics:
                view._subscriptions.pop(client.id, None)
            view._changed.notify_all()


class LiveView:
    """One run's WebSocket stream; a context manager that stops the server on the way out.

    The port is bound when the view is made, before anything runs: a port in use is an
    :class:`~auvmj.errors.InputError` naming it (``flags`` maps host and port to the flags typed).
    """

    def __init__(self, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, realtime: float = 1.0,
                 wait_for_client: bool | float = False, flags: dict[str, str] | None = None,
                 settle_s: float = SUBSCRIPTIONS_SETTLE_S) -> None:
        import foxglove

        flags = {"host": "--host", "port": "--port", "realtime": "--realtime", "wait": "--wait-for-client",
                 **(flags or {})}
        self.realtime = check_realtime(realtime, flags["realtime"])
        check_port(port, flags["port"])
        if not isinstance(host, str) or not host:
            raise InputError(f"{flags['host']} must be a host name or address to listen on, got {host!r}")
        # True: wait without a limit; a number: wait at most that many seconds (s); False: do not wait
        self.wait_for_client = wait_for_client is not False and wait_for_client is not None
        self.wait_limit_s = None if isinstance(wait_for_client, bool) else check_wait(wait_for_client, flags["wait"])
        self._wait_flag = flags["wait"]
        self._settle_s = float(settle_s)  # s, see SUBSCRIPTIONS_SETTLE_S
        self._changed = threading.Condition()
        self._subscriptions: dict[int, set[str]] = {}  # client id -> the topics it is subscribed to
        self._last_subscribed = 0.0  # time.monotonic() of the latest subscription
        self._messages: RunMessages | None = None
        self._clock = threading.Lock()  # one time message at a time, in order (the run's and the server's threads)
        self._clock_ns: int | None = None  # the simulated time published so far
        self._context = foxglove.Context()
        self.channels = RunChannels(self._context)
        try:
            self.server = foxglove.start_server(
                name="auvmj", host=host, port=port, context=self._context, server_listener=_Listener(self),
                capabilities=[foxglove.Capability.Time], message_backlog_size=BACKLOG_MESSAGES,
            )
        except RuntimeError as exc:  # FoxgloveError: Failed to bind port: Address already in use (os error 98)
            cause = str(exc).removeprefix("FoxgloveError: ").removeprefix("Failed to bind port: ")
            raise InputError(f"{flags['host']} {host} {flags['port']} {port}: cannot listen there: {cause}") from None
        self._sdk_log = _SdkLog()
        sdk = logging.getLogger(_SDK_LOG)
        self._sdk_propagate = sdk.propagate
        sdk.addHandler(self._sdk_log)
        sdk.propagate = False  # not also to the root logger's handlers (ERROR:foxglove...: lines)
        self.host = host
        self.port = self.server.port
        self.url = url(host, self.port)
        self._start = 0.0
        self._next_frame = 0.0
        self._next_scene = 0.0

    # --- clients -------------------------------------------------------------------------------

    @property
    def state_subscribers(self) -> int:
        """Clients subscribed to ``/auv/state`` now."""
        with self._changed:
            return sum(TOPIC_STATE in topics for topics in self._subscriptions.values())

    @property
    def subscribers(self) -> int:
        """Clients subscribed to any channel now."""
        with self._changed:
            return len(self._subscriptions)

    def _wait(self, done, deadline: float | None = None) -> bool:
        """Wait until ``done()`` (True) or ``deadline`` (time.monotonic(); False)."""
        with self._changed:
            while not done():
                if deadline is not None and time.monotonic() >= deadline:
                    return False
                self._changed.wait(_POLL_S)
            return True

    def _subscribed(self) -> bool:
        """A client's subscriptions are complete: one client has all the channels, or none has
        subscribed for :data:`SUBSCRIPTIONS_SETTLE_S` since the last subscription (called locked)."""
        if not self._subscriptions:
            return False
        if any(set(TOPICS) <= topics for topics in self._subscriptions.values()):
            return True
        return time.monotonic() - self._last_subscribed >= self._settle_s

    def wait_for_subscriber(self) -> None:
        """Block until a client's subscriptions are complete (see the module docstring; Ctrl-C stops
        the wait). With a time limit, no subscription within it is an :class:`AuvmjError`."""
        deadline = None if self.wait_limit_s is None else time.monotonic() + self.wait_limit_s
        if not self._wait(lambda: self._subscriptions, deadline):
            raise AuvmjError(f"{self._wait_flag} {self.wait_limit_s:g}: no client subscribed within "
                             f"{self.wait_limit_s:g} s at {self.url}")
        self._wait(self._subscribed)  # the rest of its subscriptions: at most SUBSCRIPTIONS_SETTLE_S more

    def wait_until_unsubscribed(self) -> None:
        """Publish the time of the run's last message, then block until no client is subscribed to
        any channel (Ctrl-C stops the wait)."""
        if self._messages is not None and self._messages.last_time_ns >= 0:
            self._tick(self._messages.last_time_ns)
        self._wait(lambda: not self._subscriptions)

    def _tick(self, time_ns: int | None = None) -> None:
        """Publish the simulated time: ``time_ns`` (ns; never back), or the time so far (none before the run)."""
        with self._clock:
            if time_ns is not None:
                self._clock_ns = time_ns if self._clock_ns is None else max(self._clock_ns, time_ns)
            if self._clock_ns is not None:
                self.server.broadcast_time(self._clock_ns)

    def _send_scene(self) -> None:
        """The clock so far, then the scene (at the time of the last message sent)."""
        messages = self._messages
        if messages is not None:
            now = max(messages.last_time_ns, 0)
            self._tick(now)
            self.channels.log_scene(messages.geometry, log_time=now)

    # --- the run ---------------------------------------------------------------------------------

    def attach(self, messages: RunMessages) -> None:
        """Stream the run of ``messages`` from now on (the clock of the pacing starts here)."""
        self._messages = messages
        messages.add_channels(self.channels, clock=self._tick)
        self._send_scene()  # to whoever subscribed to the scene before the run
        self._start = time.monotonic()
        self._next_frame = self._start + FRAME_S
        self._next_scene = self._start + SCENE_EVERY_S

    def pace(self, t_s: float) -> None:
        """After the control step at simulated time ``t_s`` (s): hold the run to ``realtime`` x real
        time and send the messages so far, a frame at a time."""
        now = time.monotonic()
        if self.realtime > 0.0:
            ahead = self._start + t_s / self.realtime - now
            if ahead > FRAME_S:
                time.sleep(ahead)
                self._send_frame()
                return
        if now >= self._next_frame:
            self._send_frame()

    def _send_frame(self) -> None:
        """The messages so far, and the scene again every :data:`SCENE_EVERY_S` of wall time."""
        self._messages.flush()
        now = time.monotonic()
        self._next_frame = now + FRAME_S
        if now >= self._next_scene:
            self._send_scene()
            self._next_scene = now + SCENE_EVERY_S

    def stop(self) -> None:
        self.server.stop()
        sdk = logging.getLogger(_SDK_LOG)
        sdk.removeHandler(self._sdk_log)
        sdk.propagate = self._sdk_propagate

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.stop()
        return False
