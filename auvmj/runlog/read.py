"""Reading a run log back (the layout is described in :mod:`auvmj.runlog`).

:func:`read_run_log` reads only regular files (a FIFO, a device or a directory is refused at once,
without opening it for reading). It checks the container before trusting any of it: the MCAP magic
at both ends, the footer, and the CRCs of the data and summary sections (so a truncated or
bit-flipped file is caught before a parser meets it), then reads the records with
:func:`mcap.reader.make_reader` and checks that the file is an auvmj run log whose message counts
match its status record. Every problem is a :class:`~auvmj.errors.LogFormatError` naming the file
and what is wrong; a missing or unreadable path is an :class:`~auvmj.errors.InputError`.

Memory: the file is never loaded whole. The CRCs are computed over 1 MiB reads, the mcap reader
reads one chunk at a time, and the state messages are decoded in batches of :data:`DECODE_BATCH`
into arrays sized from the file's statistics, so the memory is the decoded arrays (8 bytes per state
field and 8 for the time per control step: 112 bytes in version 3, 80 in 2) plus a chunk;
``benchmarks/bench_replay_memory.py`` measures it.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvmj.errors import InputError, LogFormatError
from auvmj.inputs import open_regular
from auvmj.runlog.format import (
    FORMAT_FIELDS,
    LOG_FORMAT,
    META_INPUTS,
    META_LOG,
    META_METRICS,
    META_STATUS,
    STATE_FIELDS,
    STATE_SCHEMA_NAME,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    TOPIC_STATE,
    TOPIC_TF,
)

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary_start, summary_offset_start, summary_crc
_DATA_END = struct.Struct("<BQI")  # opcode, record length, data_section_crc
_OP_FOOTER = 0x02
_OP_DATA_END = 0x0F
_READ_SIZE = 1 << 20  # bytes per read while computing a CRC
DECODE_BATCH = 8192  # state messages decoded at once


@dataclass(frozen=True)
class RunLog:
    """One run read back: the state signals (float64, one sample per control step), times, records."""

    path: Path
    status: str  # "complete" or "incomplete"
    failure: str  # the error that stopped an incomplete run; "" for a complete one
    time_ns: np.ndarray  # int64 simulated time, ns
    time_s: np.ndarray  # time_ns / 1e9 (may differ from the writer's float seconds in the last bit)
    theta: np.ndarray  # rad
    theta_ref: np.ndarray  # rad
    q: np.ndarray  # rad/s
    delta_cmd: np.ndarray  # rad
    delta: np.ndarray  # rad
    error: np.ndarray  # rad
    metadata: dict[str, dict[str, str]] = field(repr=False)
    metrics: dict[str, object] = field(repr=False)
    # Since format 2 (None in a version 1 log): what the controller saw, and the disturbance moment.
    theta_measured: np.ndarray | None = None  # rad
    q_measured: np.ndarray | None = None  # rad/s
    disturbance_Nm: np.ndarray | None = None  # N m
    # Since format 3 (None before): the vehicle's motion through the water.
    x_m: np.ndarray | None = None  # m along the track from the start
    depth_m: np.ndarray | None = None  # m from the trim depth, positive down
    speed_m_s: np.ndarray | None = None  # m/s through the water
    alpha: np.ndarray | None = None  # rad, angle of attack
    format: str = LOG_FORMAT
    # The files the run read (auvmj.inputs): what -> (sha256, path), checked wherever the record is
    inputs: dict[str, tuple[str, str]] = field(default_factory=dict, repr=False)

    @property
    def steps(self) -> int:
        return int(self.time_ns.size)

    def signal(self, name: str) -> np.ndarray:
        """The state field ``name`` (one of :data:`auvmj.runlog.STATE_FIELDS`)."""
        if name not in STATE_FIELDS:
            raise InputError(f"unknown state field {name!r}; expected one of {', '.join(STATE_FIELDS)}")
        value = getattr(self, name)
        if value is None:
            raise InputError(f"run log {str(self.path)!r} ({self.format}) has no state field {name!r}")
        return value


def _fail(path: Path, what: str) -> LogFormatError:
    return LogFormatError(f"run log {str(path)!r} {what}")


def _crc(f, start: int, stop: int) -> int:
    """CRC-32 of bytes [start, stop) of the open file, read 1 MiB at a time."""
    f.seek(start)
    crc, left = 0, stop - start
    while left > 0:
        block = f.read(min(_READ_SIZE, left))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc


def _check_container(path: Path, f, size: int) -> None:
    """Magic, footer and both section CRCs; raises LogFormatError on the first thing wrong."""
    if size == 0:
        raise _fail(path, "is empty (0 bytes): not an MCAP file")
    f.seek(0)
    if f.read(len(_MAGIC)) != _MAGIC:
        raise _fail(path, "is not an MCAP file: it does not start with the MCAP magic bytes")
    minimum = 2 * len(_MAGIC) + _DATA_END.size + _FOOTER.size
    f.seek(max(0, size - len(_MAGIC)))
    if size < minimum or f.read(len(_MAGIC)) != _MAGIC:
        raise _fail(
            path,
            f"is truncated ({size} bytes): it does not end with the MCAP magic bytes "
            "(cut short, or its writer never finished)",
        )
    footer_at = size - len(_MAGIC) - _FOOTER.size
    f.seek(footer_at)
    opcode, length, summary_start, _, summary_crc = _FOOTER.unpack(f.read(_FOOTER.size))
    if opcode != _OP_FOOTER or length != _FOOTER.size - 9:
        raise _fail(path, f"is corrupt: no valid MCAP footer record at byte {footer_at}")
    if summary_start == 0:
        raise _fail(path, "has no MCAP summary section: it was not written by auvmj")
    if not len(_MAGIC) + _DATA_END.size <= summary_start <= footer_at:
        raise _fail(path, f"is corrupt: its footer points the summary to byte {summary_start} of {size}")
    if summary_crc == 0:
        raise _fail(path, "has no summary CRC: it was not written by auvmj")
    computed = _crc(f, summary_start, size - len(_MAGIC) - 4)
    if computed != summary_crc:
        raise _fail(
            path, f"is corrupt: summary section CRC mismatch (stored {summary_crc:#010x}, computed {computed:#010x})"
        )
    data_end_at = summary_start - _DATA_END.size
    f.seek(data_end_at)
    opcode, length, data_crc = _DATA_END.unpack(f.read(_DATA_END.size))
    if opcode != _OP_DATA_END or length != 4:
        raise _fail(path, f"is corrupt: no MCAP data-end record before the summary at byte {summary_start}")
    if data_crc == 0:
        raise _fail(path, "has no data section CRC: it was not written by auvmj")
    computed = _crc(f, 0, data_end_at)
    if computed != data_crc:
        raise _fail(path, f"is corrupt: data section CRC mismatch (stored {data_crc:#010x}, computed {computed:#010x})")


@dataclass
class _Records:
    metadata: dict[str, dict[str, str]]
    counts: dict[str, int]  # messages per topic
    state_channel: object | None
    state_schema: object | None


def _read_records(path: Path, f) -> _Records:
    from mcap.reader import make_reader

    f.seek(0)
    reader = make_reader(f)
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        raise _fail(path, "has no MCAP statistics record: it was not written by auvmj")
    counts: dict[str, int] = {}
    state_channel = state_schema = None
    for channel in summary.channels.values():
        counts[channel.topic] = counts.get(channel.topic, 0) + summary.statistics.channel_message_counts.get(
            channel.id, 0
        )
        if channel.topic == TOPIC_STATE:
            if state_channel is not None:
                raise _fail(path, f"has two {TOPIC_STATE} channels")
            state_channel, state_schema = channel, summary.schemas.get(channel.schema_id)
    metadata: dict[str, dict[str, str]] = {}
    for record in reader.iter_metadata():
        if record.name in metadata:
            raise _fail(path, f"has two {record.name!r} metadata records")
        metadata[record.name] = dict(record.metadata)
    return _Records(metadata, counts, state_channel, state_schema)


def _read_states(path: Path, f, steps: int, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(time_ns (steps,), values (len(fields), steps)) from the ``/auv/state`` messages, decoded
    in batches straight into arrays of the size the status record gives.

    The messages come from mcap's NonSeekingReader, which reads the file once in order, one chunk at
    a time. (The SeekingReader, asked for file order, reads every chunk before it yields the first
    message: measured, 180 MB for a 67 MB log.)
    """
    from mcap.reader import NonSeekingReader

    f.seek(0)
    reader = NonSeekingReader(f)
    time_ns = np.empty(steps, dtype=np.int64)
    values = np.empty((len(fields), steps), dtype=np.float64)
    done = 0
    times: list[int] = []
    payloads: list[bytes] = []

    def decode() -> None:
        nonlocal done
        n = len(payloads)
        values[:, done : done + n] = _decode_states(path, times, payloads, fields, first=done).T
        time_ns[done : done + n] = times
        done += n
        times.clear()
        payloads.clear()

    if steps:
        for _, _, message in reader.iter_messages(topics=[TOPIC_STATE], log_time_order=False):
            if done + len(payloads) == steps:
                raise _fail(path, f"has more readable {TOPIC_STATE} messages than the {steps} steps it records")
            times.append(message.log_time)
            payloads.append(message.data)
            if len(payloads) == DECODE_BATCH:
                decode()
        if payloads:
            decode()
    if done != steps:
        raise _fail(path, f"has {done} readable {TOPIC_STATE} messages, expected {steps}")
    return time_ns, values


def _decode_states(
    path: Path, times: list[int], payloads: list[bytes], fields: tuple[str, ...], first: int = 0
) -> np.ndarray:
    """(messages, len(fields)) float64 from the JSON messages; null reads as NaN. ``first``:
    the index of the first message in the file, for the messages."""
    try:
        messages = json.loads(b"[" + b",".join(payloads) + b"]")
    except (ValueError, UnicodeDecodeError):
        messages = None
    if messages is None or len(messages) != len(payloads):
        for k, payload in enumerate(payloads):  # find the culprit for the message
            try:
                json.loads(payload)
            except (ValueError, UnicodeDecodeError) as exc:
                what = f"has {TOPIC_STATE} message {first + k} (t = {times[k]} ns) that is not JSON: {exc}"
                raise _fail(path, what) from None
        raise _fail(path, f"has {TOPIC_STATE} messages that are not one JSON object each")
    rows = []
    for k, message in enumerate(messages):
        try:
            row = [message[name] for name in fields]
            rows.append(row)
            if any(isinstance(v, bool) or isinstance(v, str) for v in row):  # JSON true is not 1 rad
                name = next(n for n, v in zip(fields, row) if isinstance(v, (bool, str)))
                raise _fail(path, f"has {TOPIC_STATE} message {first + k} (t = {times[k]} ns) whose {name} is "
                                  f"{json.dumps(message[name])}, not a number")
        except (KeyError, TypeError):
            missing = [name for name in fields if not isinstance(message, dict) or name not in message]
            raise _fail(
                path,
                f"has {TOPIC_STATE} message {first + k} (t = {times[k]} ns) without the field(s) {', '.join(missing)}",
            ) from None
    try:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), len(fields))
    except (TypeError, ValueError) as exc:
        raise _fail(path, f"has non-numeric values in {TOPIC_STATE} messages: {exc}") from None
    return values


def _decode_metrics(path: Path, record: dict[str, str]) -> dict[str, object]:
    metrics = {}
    for name, text in record.items():
        try:
            metrics[name] = json.loads(text)
        except ValueError:
            raise _fail(path, f"has metric {name!r} whose stored value {text!r} is not JSON") from None
    return metrics


def _int_field(path: Path, record: dict[str, str], key: str) -> int:
    try:
        return int(record[key])
    except (KeyError, ValueError):
        raise _fail(path, f"has an {META_STATUS!r} record without an integer {key!r}") from None


_WHAT, _EXPECTED = "run log", "an MCAP file"
_HEX = frozenset("0123456789abcdef")


def _inputs(path: Path, record: dict[str, str]) -> dict[str, tuple[str, str]]:
    """The ``auvmj.inputs`` record as what -> (sha256, path): each value 64 hexadecimal digits, a space,
    an absolute path (the writer's form); anything else is an edited or foreign log."""
    out = {}
    for what, entry in sorted(record.items()):
        digest, _, file = entry.partition(" ")
        if len(digest) != 64 or not set(digest) <= _HEX or not file.startswith("/"):
            raise _fail(path, f"has an {META_INPUTS!r} record whose {what!r} is {entry[:100]!r}; expected 64 "
                              "hexadecimal digits of a SHA-256, a space and the file's absolute path")
        out[what] = (digest, file)
    return out


def read_status(path: str | os.PathLike) -> dict[str, str] | None:
    """The ``auvmj.status`` record of the auvmj run log at ``path`` (read through the MCAP summary,
    without the messages); None if ``path`` is not a regular file holding an auvmj run log."""
    from mcap.reader import make_reader

    try:
        with open_regular(Path(path), _WHAT, _EXPECTED) as (f, _):
            if f.read(len(_MAGIC)) != _MAGIC:
                return None
            f.seek(0)
            reader = make_reader(f)
            if reader.get_summary() is None:
                return None
            records = {r.name: dict(r.metadata) for r in reader.iter_metadata() if r.name in (META_LOG, META_STATUS)}
    except Exception:
        return None
    if records.get(META_LOG, {}).get("format") not in FORMAT_FIELDS:
        return None
    return records.get(META_STATUS)


def read_run_log(path: str | os.PathLike) -> RunLog:
    """Read and check an auvmj run log; see the module docstring for what is checked."""
    p = Path(path)
    with open_regular(p, _WHAT, _EXPECTED) as (f, size):
        _check_container(p, f, size)
        try:
            records = _read_records(p, f)
        except LogFormatError:
            raise
        except Exception as exc:  # the CRCs passed, so this is a file no auvmj writer makes
            raise _fail(p, f"has MCAP records that cannot be read ({type(exc).__name__}: {exc})") from exc
        return _checked_log(p, f, records)


def _checked_log(p: Path, f, records: _Records) -> RunLog:
    meta = records.metadata
    log_record = meta.get(META_LOG)
    if log_record is None:
        raise _fail(p, f"is not an auvmj run log: it has no {META_LOG!r} metadata record")
    log_format = log_record.get("format")
    if log_format not in FORMAT_FIELDS:
        known = list(map(repr, FORMAT_FIELDS))
        raise _fail(p, f"has log format {str(log_format)[:100]!r}; this auvmj reads {', '.join(known[:-1])} and "
                       f"{known[-1]}")
    fields = FORMAT_FIELDS[log_format]
    status_record = meta.get(META_STATUS)
    if status_record is None:
        raise _fail(p, f"has no {META_STATUS!r} metadata record: its writer did not finish it")
    status = status_record.get("status")
    if status not in (STATUS_COMPLETE, STATUS_INCOMPLETE):
        raise _fail(p, f"has status {status!r}; expected {STATUS_COMPLETE!r} or {STATUS_INCOMPLETE!r}")
    steps = _int_field(p, status_record, "steps")
    inputs = _inputs(p, meta.get(META_INPUTS, {}))

    if steps and records.state_channel is None:
        raise _fail(p, f"records {steps} steps but has no {TOPIC_STATE} channel")
    if records.state_channel is not None:
        channel, schema = records.state_channel, records.state_schema
        if channel.message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
            raise _fail(p, f"has a {TOPIC_STATE} channel that is not JSON with a JSON schema")
        if schema.name != STATE_SCHEMA_NAME:
            raise _fail(p, f"has a {TOPIC_STATE} schema named {schema.name!r}; expected {STATE_SCHEMA_NAME!r}")
    for topic in (TOPIC_STATE, TOPIC_TF):
        count = records.counts.get(topic, 0)
        if count != steps:
            raise _fail(p, f"has {count} {topic} messages but its {META_STATUS!r} record says {steps} steps")
    if steps < 0:
        raise _fail(p, f"has an {META_STATUS!r} record with a negative number of steps ({steps})")
    try:
        time_ns, values = _read_states(p, f, steps, fields)
    except LogFormatError:
        raise
    except Exception as exc:  # the CRCs passed, so this is a file no auvmj writer makes
        raise _fail(p, f"has MCAP records that cannot be read ({type(exc).__name__}: {exc})") from exc
    if time_ns.size >= 2 and np.any(np.diff(time_ns) < 0):
        raise _fail(p, f"has {TOPIC_STATE} messages out of time order")
    signals = dict(zip(fields, values))
    return RunLog(
        path=p,
        status=status,
        failure=status_record.get("error", ""),
        time_ns=time_ns,
        time_s=time_ns / 1e9,
        metadata=meta,
        metrics=_decode_metrics(p, meta.get(META_METRICS, {})),
        format=log_format,
        inputs=inputs,
        **signals,
    )
