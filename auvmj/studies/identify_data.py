"""The data ``auvmj identify`` fits to: a recorded run read into named signals on one time grid, SI units.

Signals (what a trial records; names are those of ``--map`` and of a CSV header, the unit suffix says
the unit the source holds, converted to SI here):

- ``command``: the stern-plane command (rad; ``command_deg`` in degrees). Required: the fit replays it.
- ``pitch``: the hull's pitch angle, positive nose up (rad; ``pitch_deg``). Required: the fit matches it.
- ``pitch_rate`` (rad/s; ``pitch_rate_deg_s``), ``plane_angle`` (the measured stern-plane angle, rad;
  ``plane_angle_deg``): matched when present.
- ``disturbance``: an external pitch moment on the hull that was measured or known (N m,
  ``disturbance_Nm``); fed to the vehicle as it was, 0 when absent.
- ``depth`` (m, positive down; ``depth_m``), ``surge_velocity`` and ``heave_velocity`` (m/s, along and
  across the hull axis at the centre of buoyancy, heave positive down; ``_m_s``): a vehicle free in surge
  and heave (REMUS 100) needs them to start each window from the logged state, and matches them.

Sources:

- an auvmj run log (MCAP, :mod:`auvmj.runlog`): read and checked by ``read_run_log``; by default
  ``command`` = ``delta_cmd``, ``pitch`` = ``theta_measured``, ``pitch_rate`` = ``q_measured`` (what the
  sensors gave, as a trial would have), ``plane_angle`` = ``delta``, ``disturbance`` =
  ``disturbance_Nm`` of ``/auv/state``; for a vehicle the run simulated free in surge and heave (REMUS 100)
  also ``depth`` = ``depth_m`` + the trim depth, ``surge_velocity`` = ``speed_m_s`` cos ``alpha``,
  ``heave_velocity`` = ``speed_m_s`` sin ``alpha``. The log's angles are from the trim (its pitch and plane
  angle, :func:`run_log_offsets`); the signals here are absolute, as a trial's sensors and a CSV give them
  and as the vehicle's joints hold them. ``--map`` replaces any of them (a field of the log's own
  ``/auv/state`` gets the same trim);
- any other MCAP file: every signal comes from ``--map SIGNAL=/topic:field.path`` (a dotted path into
  the decoded message; a number in the path indexes a list). JSON channels are decoded here,
  protobuf channels with ``mcap-protobuf-support``, ROS 2 channels with ``mcap-ros2-support`` when it is
  installed (``pip install mcap-ros2-support``). The message's log time is its time;
- a CSV file with a header row: ``t_s`` (or ``time_s``) and the signal columns by the names above.

Every signal is resampled onto the command's own sample times, as ``mujoco.sysid`` resamples
(:meth:`mujoco.sysid.TimeSeries.resample`): linear interpolation for the measurements. The command is
taken as held from each of its samples to the next (a zero-order hold, as a controller's output is).
Bad input is one :class:`~auvmj.errors.InputError` line naming the file, signal, topic or column.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvmj.errors import InputError
from auvmj.inputs import open_regular, read_text

# signal -> (SI unit, required, what)
SIGNALS = {
    "command": ("rad", True, "stern-plane command"),
    "pitch": ("rad", True, "pitch angle, positive nose up"),
    "pitch_rate": ("rad/s", False, "pitch rate"),
    "plane_angle": ("rad", False, "measured stern-plane angle, positive trailing edge down"),
    "disturbance": ("N m", False, "external pitch moment on the hull, positive nose up"),
    # a vehicle free in surge and heave (REMUS 100) also needs these, at its centre of buoyancy:
    "depth": ("m", False, "depth, positive down"),
    "surge_velocity": ("m/s", False, "velocity along the hull axis, forward"),
    "heave_velocity": ("m/s", False, "velocity across the hull axis, positive down (body frame)"),
}
# unit suffix of a column or --map name -> (signal unit it applies to, factor to SI)
_SUFFIXES = {
    "": None,
    "_rad": ("rad", 1.0),
    "_deg": ("rad", math.pi / 180.0),
    "_rad_s": ("rad/s", 1.0),
    "_deg_s": ("rad/s", math.pi / 180.0),
    "_Nm": ("N m", 1.0),
    "_m": ("m", 1.0),
    "_m_s": ("m/s", 1.0),
}
TIME_COLUMNS = ("t_s", "time_s")

# What an auvmj run log provides for each signal (a field of /auv/state).
RUN_LOG_FIELDS = {
    "command": "delta_cmd",
    "pitch": "theta_measured",
    "pitch_rate": "q_measured",
    "plane_angle": "delta",
    "disturbance": "disturbance_Nm",
}
RUN_LOG_TOPIC = "/auv/state"
# A vehicle free in surge and heave (the log's motion "simulated": REMUS 100) also gives its depth and hull
# velocities, from /auv/state's depth_m, speed_m_s and alpha (auvmj.runlog.format).
RUN_LOG_MOTION = {"depth": "depth_m", "surge_velocity": "speed_m_s", "heave_velocity": "speed_m_s"}


@dataclass(frozen=True)
class SignalName:
    """A signal named with an optional unit suffix: ``pitch_deg`` is ``pitch`` in degrees."""

    signal: str
    factor: float  # to SI
    unit: str  # the unit the source holds it in

    @classmethod
    def parse(cls, text: str, where: str) -> SignalName:
        for suffix in sorted(_SUFFIXES, key=len, reverse=True):
            if suffix and not text.endswith(suffix):
                continue
            base = text[: len(text) - len(suffix)] if suffix else text
            if base not in SIGNALS:
                continue
            si_unit = SIGNALS[base][0]
            if not suffix:
                return cls(base, 1.0, si_unit)
            unit, factor = _SUFFIXES[suffix]
            if unit != si_unit:
                continue
            return cls(base, factor, unit if suffix in ("_m", "_m_s") else
                       suffix[1:].replace("_s", "/s").replace("Nm", "N m"))
        names = ", ".join(f"{name} ({unit})" for name, (unit, _, _) in SIGNALS.items())
        raise InputError(
            f"{where}: unknown signal {text!r}; expected one of {names}, optionally with a unit suffix"
            " (_rad, _deg, _rad_s, _deg_s, _Nm, _m, _m_s)"
        )


@dataclass(frozen=True)
class Record:
    """A run on one time grid: ``time_s`` (the command's sample times, s) and each signal in SI units."""

    source: str  # the file
    kind: str  # "auvmj run log", "MCAP", "CSV"
    time_s: np.ndarray
    signals: dict[str, np.ndarray]
    origins: dict[str, str] = field(default_factory=dict)  # signal -> where it came from, with its unit

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0]) if self.time_s.size else 0.0

    @property
    def period_s(self) -> float:
        """The median sample period (s)."""
        return float(np.median(np.diff(self.time_s))) if self.time_s.size > 1 else math.nan

    def has(self, signal: str) -> bool:
        return signal in self.signals

    def slice(self, start_s: float, stop_s: float) -> Record:
        keep = (self.time_s >= start_s - 1e-9) & (self.time_s <= stop_s + 1e-9)
        return Record(self.source, self.kind, self.time_s[keep], {k: v[keep] for k, v in self.signals.items()},
                      self.origins)


@dataclass(frozen=True)
class ChannelMap:
    """``--map SIGNAL=/topic:field.path``: where one signal comes from in an MCAP file."""

    name: SignalName
    topic: str
    path: tuple[str, ...]

    @property
    def text(self) -> str:
        return f"{self.topic}:{'.'.join(self.path)}"


def parse_maps(items: list[str] | tuple[str, ...]) -> dict[str, ChannelMap]:
    """``SIGNAL=/topic:field.path`` items by signal (each signal at most once)."""
    out: dict[str, ChannelMap] = {}
    for item in items:
        name, sep, where = item.partition("=")
        topic, colon, path = where.rpartition(":")
        if not sep or not colon or not topic or not path:
            raise InputError(f"--map expects SIGNAL=/topic:field.path (e.g. pitch_deg=/imu:euler.y), got {item!r}")
        signal = SignalName.parse(name.strip(), f"--map {item!r}")
        if signal.signal in out:
            raise InputError(f"--map {item!r}: signal {signal.signal!r} is mapped twice")
        parts = tuple(p for p in path.split("."))
        if any(not p for p in parts):
            raise InputError(f"--map {item!r}: the field path {path!r} has an empty part")
        out[signal.signal] = ChannelMap(signal, topic.strip(), parts)
    return out


def read_record(path: str | Path, maps: dict[str, ChannelMap] | None = None) -> Record:
    """The run at ``path`` (an auvmj run log, another MCAP file with ``maps``, or a CSV file)."""
    p = Path(path)
    maps = maps or {}
    with open_regular(p, "DATA", "an MCAP or CSV file") as (f, size):
        head = f.read(8)
    if head.startswith(b"\x89MCAP"):
        record = _read_mcap(p, maps)
    elif p.suffix.lower() == ".csv" or not head.startswith(b"\x89"):
        if maps:
            raise InputError(f"--map applies to MCAP files; DATA {str(p)!r} is a CSV file: name its columns instead")
        record = _read_csv(p)
    else:
        raise InputError(f"DATA {str(p)!r} is neither an MCAP file nor a CSV file")
    return _checked(record)


def _checked(record: Record) -> Record:
    missing = [name for name, (_, required, _) in SIGNALS.items() if required and name not in record.signals]
    if missing:
        raise InputError(
            f"DATA {record.source!r} has no usable {' or '.join(missing)} signal"
            f" ({', '.join(SIGNALS[m][2] for m in missing)}); name it with --map (MCAP) or a column (CSV)"
        )
    t = record.time_s
    if t.size < 2:
        raise InputError(f"DATA {record.source!r} has {t.size} command sample(s): nothing to fit")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        k = int(np.flatnonzero(~np.isfinite(t) | np.append(np.diff(t) <= 0.0, False))[0])
        raise InputError(f"DATA {record.source!r}: the command's times must increase; sample {k} has t = {t[k]!r} s")
    for name, values in record.signals.items():
        bad = ~np.isfinite(values)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"DATA {record.source!r}: signal {name} ({record.origins.get(name, name)}) is not finite at"
                f" t = {t[k]:g} s (sample {k}); remove or fill the gap"
            )
    return record


def _on_command_grid(source: str, kind: str, series: dict[str, tuple[np.ndarray, np.ndarray]],
                     origins: dict[str, str]) -> Record:
    """Resample every signal onto the command's times (linear, as mujoco.sysid's TimeSeries.resample)."""
    from mujoco.sysid import TimeSeries

    t_cmd, u = series["command"]
    start, stop = t_cmd[0], t_cmd[-1]
    signals = {"command": u}
    for name, (t, x) in series.items():
        if name == "command":
            continue
        if t.size < 2:
            raise InputError(f"DATA {source!r}: signal {name} ({origins[name]}) has {t.size} sample(s)")
        if np.any(np.diff(t) <= 0.0):
            raise InputError(f"DATA {source!r}: signal {name} ({origins[name]}) has times that do not increase")
        if t[0] > start + 1e-9 or t[-1] < stop - 1e-9:
            raise InputError(
                f"DATA {source!r}: signal {name} ({origins[name]}) covers {t[0]:g}-{t[-1]:g} s, not the command's"
                f" {start:g}-{stop:g} s"
            )
        ts = TimeSeries(t, x.reshape(-1, 1))
        signals[name] = ts.resample(t_cmd).data[:, 0]
    return Record(source, kind, t_cmd, signals, origins)


# --- CSV ------------------------------------------------------------------------------------------


def _read_csv(path: Path) -> Record:
    text = read_text(path, "DATA", "a CSV file with a header row")
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"DATA {str(path)!r} is empty: expected a CSV header row (t_s, command, pitch, ...)")
    header = [c.strip() for c in rows[0]]
    time_col = next((i for i, c in enumerate(header) if c in TIME_COLUMNS), None)
    if time_col is None:
        raise InputError(f"DATA {str(path)!r}: the CSV header {','.join(header)!r} has no time column (t_s)")
    columns: dict[str, tuple[int, SignalName]] = {}
    for i, name in enumerate(header):
        if i == time_col:
            continue
        try:
            signal = SignalName.parse(name, f"DATA {str(path)!r} column {name!r}")
        except InputError:
            continue  # other columns (a reference, notes) are not signals the fit uses
        if signal.signal in columns:
            raise InputError(f"DATA {str(path)!r}: signal {signal.signal!r} has two columns")
        columns[signal.signal] = (i, signal)
    values = np.full((len(rows) - 1, len(header)), np.nan)
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"DATA {str(path)!r} line {r}: {len(row)} fields, the header has {len(header)}")
        for i in [time_col, *(c for c, _ in columns.values())]:
            try:
                values[r - 2, i] = float(row[i])
            except ValueError:
                raise InputError(
                    f"DATA {str(path)!r} line {r}, column {header[i]!r}: {row[i]!r} is not a number") from None
    t = values[:, time_col]
    series = {s: (t, values[:, c] * name.factor) for s, (c, name) in columns.items()}
    origins = {s: f"column {header[c]} ({name.unit})" for s, (c, name) in columns.items()}
    record = Record(str(path), "CSV", t, {}, origins)
    if "command" not in series:
        return _checked(record)
    return _on_command_grid(str(path), "CSV", series, origins)


# --- MCAP ------------------------------------------------------------------------------------------


def _is_run_log(path: Path) -> bool:
    from mcap.reader import make_reader

    with open_regular(path, "DATA", "an MCAP file") as (f, _):
        try:
            reader = make_reader(f)
            return any(r.name == "auvmj.log" for r in reader.iter_metadata())
        except Exception:  # a broken file is reported by the reader that reads it
            return False


def _read_mcap(path: Path, maps: dict[str, ChannelMap]) -> Record:
    if _is_run_log(path):
        return _read_run_log(path, maps)
    if not maps:
        raise InputError(
            f"DATA {str(path)!r} is an MCAP file but not an auvmj run log: say where each signal is with"
            " --map SIGNAL=/topic:field.path (at least command and pitch)"
        )
    return _read_mapped(path, maps)


def run_log_offsets(log) -> dict[str, float]:
    """What a run log's /auv/state signals are measured from, per signal (to add for the absolute value, SI):
    the pitch from the trim pitch, the plane and its command from the trim plane angle (the run's
    ``auvmj.calibration`` record: ``trim_pitch_rad``, ``trim_plane_rad``; 0 for the paper's vehicle, which trims
    level), the depth from the trim depth (``auvmj.log`` ``geometry.trim_depth``, m). ``identify`` fits absolute
    angles and depth, as the vehicle's joints hold them and as a trial's sensors give them."""
    calibration, geometry = log.metadata.get("auvmj.calibration", {}), log.metadata.get("auvmj.log", {})

    def number(record: dict, key: str) -> float:
        try:
            value = float(record.get(key, "0"))
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise InputError(f"DATA {str(log.path)!r}: its record {key} = {record.get(key)!r} is not a number")
        return value

    pitch, plane = number(calibration, "trim_pitch_rad"), number(calibration, "trim_plane_rad")
    return {"pitch": pitch, "plane_angle": plane, "command": plane, "depth": number(geometry, "geometry.trim_depth")}


def _motion_signals(path: Path, log) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Depth (m, down, from the surface) and the hull-frame velocity (u; w, down) of the centre of buoyancy
    of a vehicle the run simulated free in surge and heave, from the log's depth_m (from the trim depth),
    speed_m_s and alpha (the speed and angle of attack of the velocity through the water, in the hull frame:
    u = V cos alpha, w = V sin alpha; the vertical plane has no sway). Empty for the paper's hull on a hinge
    (its motion fields are drawn, not simulated) and for logs before format 3."""
    if log.metadata.get("auvmj.run", {}).get("motion") != "simulated" or log.depth_m is None:
        return {}, {}
    scenario = log.metadata.get("auvmj.scenario", {}).get("toml", "")
    if scenario:
        import tomllib

        try:
            waves = float(tomllib.loads(scenario).get("disturbance", {}).get("waves_significant_height_m", 0.0))
        except (tomllib.TOMLDecodeError, TypeError, ValueError):
            waves = 0.0
        if waves:
            raise InputError(
                f"DATA {str(path)!r}: a run in waves ({waves:g} m significant height): its speed and angle of attack"
                " are through the waves' orbital flow, which the fit does not replay; identify from a run in calm"
                " water")
    offset = run_log_offsets(log)["depth"]
    speed, alpha = np.asarray(log.speed_m_s, dtype=float), np.asarray(log.alpha, dtype=float)
    signals = {"depth": np.asarray(log.depth_m, dtype=float) + offset, "surge_velocity": speed * np.cos(alpha),
               "heave_velocity": speed * np.sin(alpha)}
    origins = {"depth": f"{RUN_LOG_TOPIC}:depth_m + the trim depth {offset:.4g} (m)",
               "surge_velocity": f"{RUN_LOG_TOPIC}:speed_m_s cos(alpha) (m/s)",
               "heave_velocity": f"{RUN_LOG_TOPIC}:speed_m_s sin(alpha) (m/s)"}
    return signals, origins


def _read_run_log(path: Path, maps: dict[str, ChannelMap]) -> Record:
    from auvmj.runlog.read import read_run_log

    log = read_run_log(path)
    t = log.time_s
    offsets = run_log_offsets(log)
    signals, origins, generic = {}, {}, {}
    motion, motion_origins = _motion_signals(path, log)
    for signal, name in (RUN_LOG_FIELDS | RUN_LOG_MOTION).items():
        if signal in maps:
            generic[signal] = maps[signal]
            continue
        if signal in RUN_LOG_MOTION:
            if signal in motion:
                signals[signal], origins[signal] = motion[signal], motion_origins[signal]
            continue
        value = getattr(log, name, None)
        if value is not None:
            offset = offsets.get(signal, 0.0)
            signals[signal] = np.asarray(value, dtype=float) + offset
            origins[signal] = f"{RUN_LOG_TOPIC}:{name} ({SIGNALS[signal][0]})" if not offset else (
                f"{RUN_LOG_TOPIC}:{name} + the trim {_TRIM_WHAT[signal]} {math.degrees(offset):.4g} deg (rad)")
    if generic:  # mapped signals are read as from any MCAP file, then put on the log's grid
        mapped = _series_from_mcap(path, generic)
        # a field of the log's own /auv/state is measured from the trim as the default signal is
        for s, m in generic.items():
            if m.topic == RUN_LOG_TOPIC and offsets.get(s, 0.0):
                mapped[s] = (mapped[s][0], mapped[s][1] + offsets[s])
        series = {s: (t, v) for s, v in signals.items()} | mapped
        if "command" not in series:
            raise InputError(f"DATA {str(path)!r}: no command signal")
        origins |= {s: f"{m.text} ({m.name.unit})" + (f" + the trim's {offsets[s]:.4g}"
                                                       if m.topic == RUN_LOG_TOPIC and offsets.get(s, 0.0) else "")
                    for s, m in generic.items()}
        return _on_command_grid(str(path), "auvmj run log", series, origins)
    return Record(str(path), "auvmj run log", t, signals, origins)


_TRIM_WHAT = {"pitch": "pitch", "plane_angle": "plane angle", "command": "plane angle"}


class _JsonDecoderFactory:
    """Decodes JSON channels (the mcap library decodes protobuf and ROS 2 through its own factories)."""

    def decoder_for(self, message_encoding: str, schema):
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data)


def _decoder_factories() -> list:
    factories: list = [_JsonDecoderFactory()]
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory

        factories.append(ProtobufFactory())
    except ImportError:
        pass
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2Factory  # optional: pip install mcap-ros2-support

        factories.append(Ros2Factory())
    except ImportError:
        pass
    return factories


def _field(message: object, path: tuple[str, ...], where: str) -> float:
    value = message
    for i, part in enumerate(path):
        try:
            if isinstance(value, dict):
                value = value[part]
            elif isinstance(value, (list, tuple)) or (hasattr(value, "__getitem__") and part.isdigit()
                                                      and not hasattr(value, part)):
                value = value[int(part)]
            else:
                value = getattr(value, part)
        except (KeyError, IndexError, AttributeError, ValueError, TypeError):
            raise InputError(f"--map {where}: the messages have no field {'.'.join(path[: i + 1])!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"--map {where}: field {'.'.join(path)!r} is {type(value).__name__}, not a number")
    return float(value)


def _series_from_mcap(path: Path, maps: dict[str, ChannelMap]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from mcap.reader import make_reader

    with open_regular(path, "DATA", "an MCAP file") as (f, _):
        try:
            reader = make_reader(f, decoder_factories=_decoder_factories())
            summary = reader.get_summary()
            channels = {} if summary is None else {c.topic: c for c in summary.channels.values()}
            topics = sorted({m.topic for m in maps.values()})
            for topic in topics:
                if topic not in channels:
                    known = ", ".join(sorted(channels)) or "none"
                    raise InputError(f"--map: DATA {str(path)!r} has no topic {topic!r} (its topics: {known})")
            samples: dict[str, tuple[list[float], list[float]]] = {s: ([], []) for s in maps}
            by_topic: dict[str, list[str]] = {}
            for s, m in maps.items():
                by_topic.setdefault(m.topic, []).append(s)
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics, log_time_order=True):
                for s in by_topic[channel.topic]:
                    m = maps[s]
                    samples[s][0].append(message.log_time / 1e9)
                    samples[s][1].append(_field(decoded, m.path, f"{m.name.signal}={m.text}") * m.name.factor)
        except InputError:
            raise
        except Exception as exc:  # the decoders' own errors: an encoding no installed decoder reads, a bad message
            raise InputError(f"DATA {str(path)!r}: cannot decode the mapped channels ({type(exc).__name__}: {exc})"
                             " (ROS 2 messages need: pip install mcap-ros2-support)") from None
    out = {}
    for s, (times, values) in samples.items():
        if not times:
            raise InputError(f"--map {s}={maps[s].text}: topic {maps[s].topic!r} has no messages in DATA {str(path)!r}")
        out[s] = (np.asarray(times), np.asarray(values))
    return out


def _read_mapped(path: Path, maps: dict[str, ChannelMap]) -> Record:
    series = _series_from_mcap(path, maps)
    origins = {s: f"{m.text} ({m.name.unit})" for s, m in maps.items()}
    if "command" not in series:
        return _checked(Record(str(path), "MCAP", np.array([]), {}, origins))
    return _on_command_grid(str(path), "MCAP", series, origins)
