"""The run log's writer: :class:`RunMessages` (the messages of a run, to every channel it has) and
:class:`RunLogWriter` (those messages to an MCAP file, atomically; see :mod:`auvmj.runlog.format` for
the contract and its atomicity rules)."""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import platform
from array import array
from collections.abc import Callable, Mapping
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np

from auvmj.errors import InputError, OutputError
from auvmj.outputs import check_output_file, deferred, output_error, temporary_file
from auvmj.runlog.encode import encode_states, encode_transforms, scene_update, trail_update
from auvmj.runlog.format import (
    DEFAULT_BLOCK_STEPS,
    FRAME_HULL,
    FRAME_PLANE,
    FRAME_WORLD,
    LOG_FORMAT,
    MAX_TIME_NS,
    META_LOG,
    META_METRICS,
    META_STATUS,
    META_VERSIONS,
    NS_PER_S,
    STATE_FIELDS,
    STATE_UNITS,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TF,
    TOPIC_TRAIL,
    TRAIL_EVERY_S,
    TRAIL_MAX_POINTS,
    TRAIL_SAMPLE_S,
    VERSIONED_PACKAGES,
    WRITER_RECORDS,
    LogGeometry,
    incomplete_path,
    state_json_schema,
)


def software_versions() -> dict[str, str]:
    """Python's version and those of :data:`VERSIONED_PACKAGES`, without importing them."""
    out = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_log_path(path: str | os.PathLike, *, overwrite: bool = False, flag: str = "log path") -> Path:
    """Check that a log can be written at ``path`` (call it before simulating); return it as a Path.

    See :func:`auvmj.outputs.check_output_file`: the name must end in ``.mcap``, its directory must
    exist and take new files, and an existing file is refused unless ``overwrite``. ``flag`` names
    the path in messages (``--log`` in the CLI).
    """
    return check_output_file(path, flag=flag, suffix=".mcap", overwrite=overwrite)


def _check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    if not isinstance(metadata, Mapping):
        raise InputError(f"metadata must be a mapping of record name -> {{str: str}}, got {type(metadata).__name__}")
    out: dict[str, dict[str, str]] = {}
    for name in sorted(metadata, key=str):
        record = metadata[name]
        if not isinstance(name, str) or not name:
            raise InputError(f"metadata record names must be non-empty strings, got {name!r}")
        if name in WRITER_RECORDS:
            raise InputError(f"metadata record {name!r} is written by the run log itself; choose another name")
        if not isinstance(record, Mapping):
            raise InputError(f"metadata record {name!r} must be a mapping of str -> str, got {type(record).__name__}")
        for key, value in record.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise InputError(
                    f"metadata record {name!r}: keys and values must be strings, got {key!r}: {value!r}"
                )
        out[name] = {key: record[key] for key in sorted(record)}
    return out


def _json_value(value: object) -> object:
    """``json.dumps`` fallback for numpy scalars (np.bool_, np.int64, ...)."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _metrics_record(metrics: Mapping[str, object]) -> dict[str, str]:
    if not isinstance(metrics, Mapping):
        raise InputError(f"metrics must be a mapping of name -> value, got {type(metrics).__name__}")
    out = {}
    for name in sorted(metrics, key=str):
        if not isinstance(name, str):
            raise InputError(f"metric names must be strings, got {name!r}")
        try:
            out[name] = json.dumps(metrics[name], sort_keys=True, default=_json_value)
        except (TypeError, ValueError) as exc:
            raise InputError(f"metric {name!r} = {metrics[name]!r} cannot be stored as JSON: {exc}") from None
    return out


# --- The writer ----------------------------------------------------------------------------------


class _Sink:
    """The file the SDK writes through. The SDK only logs a failed write and carries on (or, from its
    first records, raises a RuntimeError that does not say why), so the first OSError of a write, a
    flush or a seek (which writes the buffer first) is kept here, with its errno, for
    :class:`RunLogWriter` to stop on."""

    def __init__(self, file) -> None:
        self.file = file
        self.error: OSError | None = None

    def write(self, data) -> int:
        try:
            return self.file.write(data)
        except OSError as exc:
            self._failed(exc)
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        try:  # a buffered file writes what it holds before it seeks: a full disk shows here first
            return self.file.seek(offset, whence)
        except OSError as exc:
            self._failed(exc)
            raise

    def flush(self) -> None:
        try:
            self.file.flush()
        except OSError as exc:
            self._failed(exc)
            raise

    def _failed(self, exc: OSError) -> None:
        if self.error is None:
            self.error = exc
            _SdkWriteWarnings.failing += 1


class _SdkWriteWarnings(logging.Filter):
    """Drops the SDK's "error logging message" warnings (one per message after a failed write)
    while one of our sinks has failed: that error is reported once, by the writer, instead."""

    failing = 0  # sinks with an error whose writer is still open

    def filter(self, record: logging.LogRecord) -> bool:
        return not (self.failing and "error logging message" in record.getMessage())


logging.getLogger("foxglove.log_sink_set").addFilter(_SdkWriteWarnings())


class RunChannels:
    """The run's four channels on one :class:`foxglove.Context`: every sink of that context (an MCAP
    file, a WebSocket server) gets what is logged on them. Made in the order the file numbers them."""

    def __init__(self, context) -> None:
        import foxglove
        from foxglove.channels import SceneUpdateChannel
        from foxglove.messages import FrameTransforms

        self.tf = foxglove.Channel(
            TOPIC_TF, schema=FrameTransforms.get_schema(), message_encoding="protobuf", context=context
        )
        self.state = foxglove.Channel(TOPIC_STATE, schema=state_json_schema(), context=context)
        self.scene = SceneUpdateChannel(TOPIC_SCENE, context=context)
        self.trail = SceneUpdateChannel(TOPIC_TRAIL, context=context)

    def log_scene(self, geometry: LogGeometry, log_time: int = 0) -> None:
        """The hull and the stern plane (:func:`scene_update`), at ``log_time`` (ns)."""
        with deferred():
            self.scene.log(scene_update(geometry), log_time=log_time)

    def close(self) -> None:
        with deferred():
            for channel in (self.tf, self.state, self.trail):
                channel.close()


class RunMessages:
    """A run's ``/tf`` and ``/auv/state`` messages: one per control step, buffered, encoded a block at
    a time (:func:`encode_transforms`, :func:`encode_states`) and logged, the same bytes, on every
    :class:`RunChannels` added (the log file's, the live view's), with the ``/auv/trail`` updates in
    between at their times (:func:`trail_update`; the trail's samples are taken by simulated time, so
    the messages do not depend on where blocks end). Without a file (``auvmj run --live`` alone) it is
    used as it is; :class:`RunLogWriter` is one with a file.
    """

    def __init__(self, geometry: LogGeometry, *, block_steps: int = DEFAULT_BLOCK_STEPS) -> None:
        if not isinstance(geometry, LogGeometry):
            raise InputError(f"geometry must be a LogGeometry, got {type(geometry).__name__}")
        if not (isinstance(block_steps, int) and block_steps >= 1):
            raise InputError(f"block_steps must be an integer >= 1, got {block_steps!r}")
        self.geometry = geometry
        self._block_values = block_steps * (1 + len(STATE_FIELDS))
        self._buffer = array("d")  # t_s then the state fields, step after step
        self._steps = 0
        self._last_ns = -1
        self._finished = False
        self._closed = False
        self._targets: list[tuple[RunChannels, Callable[[int], None] | None]] = []
        self._sink: _Sink | None = None  # a file whose first failed write stops a block (RunLogWriter)
        # The trail: (t_ns, x, z) samples of the path (world frame, m), the next times to sample and to send
        self._trail: list[tuple[int, float, float]] = []
        self._trail_sample_ns = round(TRAIL_SAMPLE_S * NS_PER_S)
        self._trail_every_ns = round(TRAIL_EVERY_S * NS_PER_S)
        self._next_sample_ns = 0
        self._next_trail_ns = 0
        self._trail_sent_ns = -1  # time of the last trail message
        self._last_position: tuple[float, float] | None = None  # (x, z) at the last step sent

    def add_channels(self, channels: RunChannels, clock: Callable[[int], None] | None = None) -> None:
        """Log every message from now on on ``channels`` too; ``clock(t_ns)``, if given, is called
        before each block goes out on them with the simulated time (ns) of its first message (the
        live view publishes it as the server's time)."""
        self._targets.append((channels, clock))

    @property
    def steps(self) -> int:
        """Control steps logged so far."""
        return self._steps + len(self._buffer) // (1 + len(STATE_FIELDS))

    @property
    def last_time_ns(self) -> int:
        """Simulated time (ns) of the last message sent; -1 before the first."""
        return self._last_ns

    def log_step(
        self,
        t_s: float,
        theta: float,
        theta_ref: float,
        q: float,
        delta_cmd: float,
        delta: float,
        error: float,
        theta_measured: float | None = None,
        q_measured: float | None = None,
        disturbance_Nm: float = 0.0,
        x_m: float = 0.0,
        depth_m: float = 0.0,
        speed_m_s: float = math.nan,
        alpha: float = math.nan,
    ) -> None:
        """Record one control step: simulated time (s), angles (rad), pitch rate q (rad/s), the
        measurements the controller saw (default: the truth, perfect sensors), the disturbance
        moment (N m) and the vehicle's motion: distance along the track (m), depth from trim (m,
        positive down), speed through the water (m/s) and angle of attack (rad) (default: still at
        the start, speed and angle of attack unknown, logged as null).

        Cheap: values are only buffered; times are checked (finite, >= 0, non-decreasing) when the
        block is encoded, every ``block_steps`` steps and at the end. The log keeps the time as
        ``round(t_s * 1e9)`` ns; the state values are kept exactly.
        """
        if self._finished or self._closed:
            raise RuntimeError(f"{type(self).__name__}.log_step() after finish() or after the log was closed")
        buffer = self._buffer
        buffer.extend((t_s, theta, theta_ref, q, delta_cmd, delta, error,
                       theta if theta_measured is None else theta_measured, q if q_measured is None else q_measured,
                       disturbance_Nm, x_m, depth_m, speed_m_s, alpha))
        if len(buffer) >= self._block_values:
            self.flush()

    def flush(self) -> None:
        """Encode the buffered steps and log them on every channel set."""
        if not self._buffer:
            return
        block = np.frombuffer(self._buffer, dtype=np.float64).reshape(-1, 1 + len(STATE_FIELDS)).copy()
        self._buffer = array("d")
        t_s = block[:, 0]
        bad = ~np.isfinite(t_s) | (t_s < 0.0) | (t_s * NS_PER_S >= MAX_TIME_NS)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"log_step: simulated time must be finite and in [0, {MAX_TIME_NS / NS_PER_S:.0f}) s; "
                f"step {self._steps + k} has t = {float(t_s[k])!r} s"
            )
        time_ns = np.rint(t_s * NS_PER_S).astype(np.int64)
        back = np.flatnonzero(np.diff(np.concatenate(([self._last_ns], time_ns))) < 0)
        if back.size:
            k = int(back[0])
            previous = self._last_ns if k == 0 else int(time_ns[k - 1])
            raise InputError(
                f"log_step: simulated time must not decrease; step {self._steps + k} has t = {float(t_s[k])!r} s "
                f"after {previous / NS_PER_S!r} s"
            )
        state = block[:, 1:]
        theta = state[:, STATE_FIELDS.index("theta")]
        delta = state[:, STATE_FIELDS.index("delta")]
        x = state[:, STATE_FIELDS.index("x_m")]
        z = -(self.geometry.trim_depth + state[:, STATE_FIELDS.index("depth_m")])  # world z, up
        transforms = encode_transforms(time_ns, theta, delta, self.geometry, x, z)
        states = encode_states(state)
        trails = self._trail_messages(time_ns, x, z)
        sink = self._sink
        times = time_ns.tolist()
        ends = [k + 1 for k, _ in trails] + [len(times)]  # steps up to each trail message, then the rest
        with deferred():  # a signal waits for the end of the block (tens of ms)
            for channels, clock in self._targets:
                if clock is not None:
                    clock(int(time_ns[0]))
                log_tf, log_state = channels.tf.base.log, channels.state.base.log
                start = 0
                for end, trail in zip(ends, [*trails, None]):
                    for ns, tf_msg, state_msg in zip(times[start:end], transforms[start:end], states[start:end]):
                        log_tf(tf_msg, ns)
                        log_state(state_msg, ns)
                        if sink is not None and sink.error is not None:
                            break
                    if sink is not None and sink.error is not None:
                        break
                    if trail is not None:
                        channels.trail.log(trail[1], log_time=times[trail[0]])
                    start = end
        self._steps += len(states)
        self._last_ns = int(time_ns[-1])
        self._last_position = (float(x[-1]), float(z[-1]))

    def _trail_messages(self, time_ns: np.ndarray, x: np.ndarray, z: np.ndarray) -> list[tuple[int, object]]:
        """Sample the path in this block and make its trail messages: [(step in the block, message)]."""
        out = []
        n = time_ns.size
        while True:
            due = min(self._next_sample_ns, self._next_trail_ns)
            k = int(np.searchsorted(time_ns, due, side="left"))  # the first step at or after it
            if k >= n:
                return out
            t = int(time_ns[k])
            if t >= self._next_sample_ns:
                self._trail.append((t, float(x[k]), float(z[k])))
                if len(self._trail) > TRAIL_MAX_POINTS:  # twice as sparse (the newest is kept: the count is odd)
                    self._trail = self._trail[::2]
                    self._trail_sample_ns *= 2
                self._next_sample_ns = (t // self._trail_sample_ns + 1) * self._trail_sample_ns
            if t >= self._next_trail_ns:
                out.append((k, self._trail_update(t, float(x[k]), float(z[k]))))
                self._next_trail_ns = (t // self._trail_every_ns + 1) * self._trail_every_ns

    def _trail_update(self, t: int, x: float, z: float) -> object:
        """The trail message at ``t`` (ns), the vehicle at ``(x, z)``: the samples so far and that point."""
        points = self._trail if self._trail and self._trail[-1][0] == t else [*self._trail, (t, x, z)]
        self._trail_sent_ns = t
        return trail_update(t, [p[1] for p in points], [p[2] for p in points], self.geometry)

    def _end_trail(self) -> None:
        """The trail message at the last step sent, unless one went out then (the path to its end)."""
        if self._last_position is None or self._trail_sent_ns == self._last_ns:
            return
        message = self._trail_update(self._last_ns, *self._last_position)
        with deferred():
            for channels, _ in self._targets:
                channels.trail.log(message, log_time=self._last_ns)

    def finish(self, metrics: Mapping[str, object]) -> None:
        """Send the remaining steps; no more after this (``metrics`` are for a file, see RunLogWriter)."""
        if self._finished or self._closed:
            raise RuntimeError(f"{type(self).__name__}.finish() called twice or after the log was closed")
        self.flush()
        self._end_trail()
        self._finished = True

    def __enter__(self) -> RunMessages:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._closed = True
        return False


class RunLogWriter(RunMessages):
    """Writes one run's MCAP log; use it as a context manager and call :meth:`finish` at the end.

    >>> with RunLogWriter(path, geometry=geometry, metadata={"auvmj.run": {...}}) as log:
    ...     for each control step: log.log_step(t, theta, theta_ref, q, delta_cmd, delta, error)
    ...     log.finish(metrics.to_dict())

    The constructor checks the path (:func:`check_log_path`; an existing file only with
    ``overwrite``) and the metadata and opens its own temporary file beside PATH, so a bad path
    fails before the simulation starts. See the module docstring for what each way out leaves.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        geometry: LogGeometry,
        metadata: Mapping[str, Mapping[str, str]],
        block_steps: int = DEFAULT_BLOCK_STEPS,
        overwrite: bool = False,
    ) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self.path = check_log_path(path, overwrite=overwrite)
        super().__init__(geometry, block_steps=block_steps)
        records = _check_metadata(metadata)
        self._partial: Path | None = None
        self._file = self._sink = self._writer = None

        self._context = foxglove.Context()
        # lz4: a third of the per-step cost of zstd for 40 % more bytes (benchmarks/bench_log_write.py)
        options = MCAPWriteOptions(compression=MCAPCompression.Lz4, compression_threads=0)
        versions = software_versions()
        try:
            with deferred():  # SDK calls write through Python (see auvmj.outputs)
                try:
                    fd, self._partial = temporary_file(self.path)
                except OSError as exc:
                    raise output_error(self.path, exc, "the log") from None
                self._file = os.fdopen(fd, "wb")
                self._sink = _Sink(self._file)
                self._writer = foxglove.open_mcap(self._sink, context=self._context, writer_options=options)
                self._channels = RunChannels(self._context)
                self.add_channels(self._channels)
                self._writer.write_metadata(META_LOG, self._log_record())
                self._writer.write_metadata(META_VERSIONS, versions)
                for name, record in records.items():
                    self._writer.write_metadata(name, record)
                self._channels.log_scene(geometry, log_time=0)
            self._check_writes()
        except BaseException as exc:
            # With (almost) no byte free the SDK raises RuntimeError ("MCAP error: I/O error") from its
            # first writes instead of logging: the sink holds the real cause, reported as every write error is
            failed = self._sink.error if self._sink is not None and isinstance(exc, Exception) else None
            self._discard()
            if failed is not None and not isinstance(exc, OutputError):
                raise output_error(self.path, failed, "the log") from None
            raise

    def _log_record(self) -> dict[str, str]:
        record = {
            "format": LOG_FORMAT,
            "time": "simulated time, integer ns from the start of the run",
            "state_fields": ",".join(STATE_FIELDS),
            "state_units": ",".join(STATE_UNITS[name] for name in STATE_FIELDS),
            "frames": f"{FRAME_WORLD}>{FRAME_HULL}>{FRAME_PLANE}",
            "topic.tf": TOPIC_TF,
            "topic.scene": TOPIC_SCENE,
            "topic.state": TOPIC_STATE,
            **self.geometry.to_metadata(),
        }
        return dict(sorted(record.items()))

    def flush(self) -> None:
        """Encode the buffered steps and write them (and hand them to any other channels added)."""
        super().flush()
        self._check_writes()

    def _check_writes(self) -> None:
        """Raise the first failed write as an OutputError naming PATH (see :class:`_Sink`)."""
        if self._sink is not None and self._sink.error is not None:
            raise output_error(self.path, self._sink.error, "the log")

    def _write_end(self, metrics: dict[str, str] | None, error: str | None) -> None:
        """The trail's last message, the metrics and the status; an OutputError if a write failed (the SDK
        raises from a metadata write that failed rather than logging it)."""
        try:
            self._end_trail()
            with deferred():
                self._write_records(metrics, error)
        except Exception:
            self._check_writes()
            raise
        self._check_writes()

    def _write_records(self, metrics: dict[str, str] | None, error: str | None) -> None:
        if metrics:
            self._writer.write_metadata(META_METRICS, metrics)
        status = {
            "status": STATUS_COMPLETE if error is None else STATUS_INCOMPLETE,
            "steps": str(self._steps),
            "end_time_ns": str(max(self._last_ns, 0)),
        }
        if error is not None:
            status["error"] = error
        self._writer.write_metadata(META_STATUS, dict(sorted(status.items())))

    def _close(self) -> None:
        """Finish the MCAP and the file (flushed and synced to disk); an OutputError if a write failed."""
        if self._closed:
            return
        self._closed = True
        try:
            self._channels.close()
            with deferred():
                self._writer.close()
        except Exception:
            self._check_writes()  # the SDK's "write after a failed write" hides the real cause
            raise
        self._check_writes()
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        except OSError as exc:
            raise output_error(self.path, exc, "the log") from None

    def _rename(self, target: Path) -> None:
        try:
            os.replace(self._partial, target)
        except OSError as exc:
            raise output_error(target, exc, "the log") from None
        self._partial = None

    def _discard(self) -> None:
        """Close and remove the temporary file; never raises."""
        self._closed = True
        if self._sink is not None and self._sink.error is not None:
            self._sink.error = None
            _SdkWriteWarnings.failing -= 1
        with deferred():
            for close in (getattr(self._writer, "close", None), getattr(self._file, "close", None)):
                if close is not None:
                    with contextlib.suppress(Exception):
                        close()
        if self._partial is not None:
            with contextlib.suppress(OSError):
                self._partial.unlink(missing_ok=True)
            self._partial = None

    def finish(self, metrics: Mapping[str, object]) -> Path:
        """Write the remaining steps, the metrics and status ``complete``; move the file to PATH."""
        if self._finished or self._closed:
            raise RuntimeError("RunLogWriter.finish() called twice or after the log was closed")
        record = _metrics_record(metrics)
        try:
            self.flush()
            self._write_end(record, None)
            self._close()
            self._rename(self.path)
        except OutputError:
            self._discard()
            raise
        self._finished = True
        stale = incomplete_path(self.path)
        if _is_auvmj_log(stale, status=STATUS_INCOMPLETE):  # an earlier failed run's; PATH supersedes it
            with contextlib.suppress(OSError):
                stale.unlink()
        return self.path

    def _fail(self, exc: BaseException) -> Path | None:
        """Complete the file as ``incomplete`` at NAME.incomplete.mcap; on trouble, remove it."""
        error = f"{type(exc).__name__}: {exc}"
        target = incomplete_path(self.path)
        try:
            if target.exists() and not _is_auvmj_log(target):
                self._discard()
                exc.add_note(f"auvmj: no incomplete run log kept: {target} exists and is not an auvmj log")
                return None
            try:
                self.flush()
            except OutputError:
                raise
            except Exception as flush_exc:
                error += f" (the last buffered steps were not logged: {type(flush_exc).__name__}: {flush_exc})"
            self._write_end(None, error)
            self._close()
            self._rename(target)
            return target
        except Exception as write_exc:
            self._discard()
            exc.add_note(f"auvmj: the incomplete run log could not be written: {write_exc}")
            return None
        except BaseException:
            self._discard()
            raise

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._finished:
            return False
        if exc is None:
            missing = RuntimeError("the run ended without RunLogWriter.finish()")
            target = self._fail(missing)
            kept = f"the log was marked incomplete: {target}" if target else "no log was kept"
            raise RuntimeError(f"RunLogWriter.finish() was not called; {kept}")
        if isinstance(exc, (KeyboardInterrupt, OutputError)) or self._closed:
            self._discard()
            return False
        target = self._fail(exc)
        if target is not None:
            exc.add_note(f"auvmj: incomplete run log written to {target}")
        return False


def _is_auvmj_log(path: Path, status: str | None = None) -> bool:
    """Whether ``path`` is a regular file holding an auvmj run log (with ``status``, if given)."""
    from auvmj.runlog.read import read_status

    found = read_status(path)
    return found is not None and (status is None or found.get("status") == status)
