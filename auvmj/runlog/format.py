"""The run log's format, the contract every writer and reader keeps: one MCAP file per run, in Foxglove's own schemas, so it replays in Foxglove as it is.

Version 3 (``auvmj-runlog/3``, written now; the reader reads 1, 2 and 3 and refuses any other in one
line). Channels (all times are simulated time in integer nanoseconds from the start of the run, used
for the MCAP ``log_time`` and ``publish_time`` and for every message's own ``timestamp``):

- ``/tf`` (protobuf ``foxglove.FrameTransforms``), one message per control step with two transforms:
  ``world -> hull``: the translation ``(x_m, 0, -(trim_depth + depth_m))`` (since version 3; none
  before) and a right-handed rotation by ``theta`` about the hull's y axis (the axis of a MuJoCo hinge
  ``axis="0 1 0"``; ``LogGeometry.pitch_axis_y = -1`` for ``axis="0 -1 0"``); ``hull -> stern_plane``:
  translation ``(hinge_x, 0, hinge_z)`` and a rotation by ``delta`` about y (sign from
  ``plane_axis_y``). Quaternions are Foxglove's (x, y, z, w). The ``world`` frame: x along the track
  from where the vehicle's origin (REMUS: its centre of buoyancy) was at t = 0, z up, its origin at the
  sea surface above that point when the vehicle knows its depth (``geometry.trim_depth`` > 0), at the
  vehicle's own origin otherwise.
- ``/auv/scene`` (protobuf ``foxglove.SceneUpdate``), once at t = 0 with lifetime 0 (forever):
  the hull as an ellipsoid (length x diameter x diameter) in frame ``hull`` and the stern plane as a
  box (chord x span x thickness) in frame ``stern_plane``; Foxglove sizes are full lengths.
- ``/auv/trail`` (protobuf ``foxglove.SceneUpdate``, since version 3), at t = 0, every
  :data:`TRAIL_EVERY_S` of simulated time and at the last step, in frame ``world``, each message
  replacing the last (same entity ids, lifetime 0), so a viewer that seeks needs only the latest:
  ``trail``, the path so far (a line strip through the vehicle's origin sampled every
  :data:`TRAIL_SAMPLE_S`, the spacing doubled whenever it would pass :data:`TRAIL_MAX_POINTS` points,
  and the position now); ``grid``, depth lines every :data:`GRID_M` (horizontal, at constant depth)
  and lines across the track every :data:`GRID_M`, in the vertical plane ``y = GRID_Y_M`` behind the
  vehicle as the layout's camera sees it, around where the vehicle is (never above the surface); and
  ``surface``, the sea surface as a translucent plate at z = 0, when the depth is known.
- ``/auv/state`` (JSON, schema ``auvmj.PitchState`` in ``jsonschema``), one message per control
  step: ``theta``, ``theta_ref``, ``delta_cmd``, ``delta``, ``error`` in rad and ``q`` in rad/s (the
  truth), ``theta_measured`` (rad) and ``q_measured`` (rad/s), what the controller saw, and
  ``disturbance_Nm``, the external pitch moment (N m); since version 3 the vehicle's motion through
  the water: ``x_m`` (m along the track), ``depth_m`` (m from the trim depth, positive down),
  ``speed_m_s`` (m/s through the water) and ``alpha`` (rad, the angle of attack: of the velocity
  relative to the water in the hull frame, positive with the flow from below); the plane's angle is
  ``delta``. Version 1 logs had the first six fields, version 2 the first nine. Numbers are the
  shortest text that reads back to the same float64; a non-finite value (JSON has no NaN) is written
  as ``null`` and reads back as NaN.

Metadata records (MCAP metadata: name -> {str: str}), in this order:

- ``auvmj.log`` (writer): ``format`` (``auvmj-runlog/3``), ``time``, ``state_fields``, frames,
  topics, and ``geometry.*`` (metres, repr of the float).
- ``auvmj.versions`` (writer): ``python`` and the installed versions of the packages in
  :data:`VERSIONED_PACKAGES`, read with :mod:`importlib.metadata` ("not installed" if absent).
- the caller's records, sorted by name, keys sorted. The closed-loop code supplies
  ``auvmj.run`` (``controller``, ``params`` as JSON, ``mode``, ``amplitude_rad`` and
  ``step_time_s``, which ``auvmj replay`` needs, optionally ``metrics_u`` naming the state field
  the metrics took as actuator signal, default ``delta_cmd``, and ``settling_band``, default 0.02;
  since version 2 also ``reference_kind`` (step metrics only for ``step``), ``transient_s``,
  ``deflection_limit_rad`` and ``rate_limit_rad_s`` (``none`` in ideal mode), for the tracking
  figures; since version 3 always ``vehicle`` (``paper``, ``remus100`` or a vehicle file's name, its
  path in ``auvmj.model`` and ``auvmj.inputs``; version 2 named only a vehicle other than the paper's) and ``motion``, how ``x_m``, ``depth_m``,
  ``speed_m_s`` and ``alpha`` were obtained: ``simulated`` (a vehicle free in surge and heave) or
  ``nominal: ...`` (a hull on a hinge, the paper's: drawn advancing at its nominal speed at constant depth,
  so ``x_m`` = speed x t, ``depth_m`` = 0, ``speed_m_s`` the nominal speed and ``alpha`` = ``theta``)),
  ``auvmj.model`` (``path``: the committed vehicle file the simulated MJCF equals, or how it was made;
  ``sha256`` of that MJCF), ``auvmj.calibration``, for a run of a scenario ``auvmj.scenario``
  (``toml``: the resolved scenario, which ``auvmj run --scenario-from`` runs again) and, for a run
  that read files (a scenario's, or a run without one whose controller came from a file: the studies'),
  ``auvmj.inputs`` (part of the contract since version 3, where the reader checks
  it; version 2 logs may have it too): one key per file, ``reference`` (a reference CSV),
  ``controller`` (a user's controller file), ``vehicle`` (a vehicle file), each ``"SHA256 PATH"``
  (64 hexadecimal digits of the file's SHA-256, a space, its absolute path), which ``--scenario-from``
  checks before it runs again. Empty records are not stored
  (MCAP writers drop them). The four names the writer writes itself are refused.
- ``auvmj.metrics`` (writer, at :meth:`RunLogWriter.finish`): each metric name -> its value as JSON
  text (``12.5``, ``true``, ``null``, ``NaN``), so types survive the string map.
- ``auvmj.status`` (writer, last): ``status`` = ``complete`` | ``incomplete``, ``steps``,
  ``end_time_ns``, and for an incomplete run ``error`` (exception type and message).

Atomicity: each writer writes its own temporary file beside PATH (``.NAME.<random>.partial``, see
:mod:`auvmj.outputs`) and renames it to PATH only when complete, so PATH is never half-written and
two runs on one PATH both end with one complete log (the later rename wins). An existing PATH is
refused when the writer starts unless ``overwrite=True``. Leaving the ``with`` block by
``KeyboardInterrupt`` (Ctrl-C, and SIGTERM/SIGHUP in the CLI, see :class:`auvmj.errors.Interrupted`)
removes the temporary file (no log at all). A write error (a full disk, a vanished directory) stops
the run at the first failed write with an :class:`~auvmj.errors.OutputError` naming PATH and the
cause, and removes the temporary file, wherever it happens (the first bytes of the file, its
metadata, the messages, the end; with no byte free the SDK itself raises, and that is reported the
same way); the Foxglove SDK, which only logs such errors, is kept from printing a warning per
message. Any other exception writes a complete, readable MCAP marked ``incomplete`` at
``NAME.incomplete.mcap`` (not over a file of that name that is not an auvmj log) and lets the
exception propagate. A successful finish removes a stale ``NAME.incomplete.mcap`` only if it is an
auvmj log marked incomplete.

Speed: :meth:`RunLogWriter.log_step` only appends fourteen floats to a buffer (well under 1 us); every
``block_steps`` steps and at the end the block is encoded with numpy (protobuf transforms from a
fixed layout, JSON numbers by orjson) and handed to the Foxglove SDK's MCAP writer.
``benchmarks/bench_log_write.py`` measures the whole cost per control step.

The same messages, live: :class:`RunMessages` encodes each block (and the trail) once and logs it on
every :class:`RunChannels` it has, the file's and those of ``auvmj run --live``'s WebSocket server
(:mod:`auvmj.runlog.live`, on a context of its own), so the stream and the log carry the same bytes;
without ``--log`` a :class:`RunMessages` without a file feeds the stream alone.

Files are deterministic: no wall-clock time anywhere (the MCAP header names the SDK's version only),
metadata in a fixed order, lz4-compressed chunks written on the calling thread.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

from auvmj.errors import InputError
from auvmj.plant import require_finite

LOG_FORMAT = "auvmj-runlog/3"
# Versions 1 and 2 (still read by auvmj.runlog.read) had the first six and the first nine fields.
V1_STATE_FIELDS = ("theta", "theta_ref", "q", "delta_cmd", "delta", "error")
V2_STATE_FIELDS = (*V1_STATE_FIELDS, "theta_measured", "q_measured", "disturbance_Nm")
MOTION_FIELDS = ("x_m", "depth_m", "speed_m_s", "alpha")  # since version 3
STATE_FIELDS = (*V2_STATE_FIELDS, *MOTION_FIELDS)
FORMAT_FIELDS = {"auvmj-runlog/1": V1_STATE_FIELDS, "auvmj-runlog/2": V2_STATE_FIELDS, LOG_FORMAT: STATE_FIELDS}
STATE_UNITS = {"theta": "rad", "theta_ref": "rad", "q": "rad/s", "delta_cmd": "rad", "delta": "rad", "error": "rad",
               "theta_measured": "rad", "q_measured": "rad/s", "disturbance_Nm": "N m",
               "x_m": "m", "depth_m": "m", "speed_m_s": "m/s", "alpha": "rad"}

TOPIC_TF = "/tf"
TOPIC_SCENE = "/auv/scene"
TOPIC_STATE = "/auv/state"
TOPIC_TRAIL = "/auv/trail"
FRAME_WORLD = "world"
FRAME_HULL = "hull"
FRAME_PLANE = "stern_plane"
STATE_SCHEMA_NAME = "auvmj.PitchState"

META_LOG = "auvmj.log"
META_VERSIONS = "auvmj.versions"
META_METRICS = "auvmj.metrics"
META_STATUS = "auvmj.status"
META_INPUTS = "auvmj.inputs"  # the files the run read, by content (a caller's record; checked since version 3)
WRITER_RECORDS = (META_LOG, META_VERSIONS, META_METRICS, META_STATUS)
STATUS_COMPLETE = "complete"
STATUS_INCOMPLETE = "incomplete"

VERSIONED_PACKAGES = (
    "auvmj", "numpy", "scipy", "control", "mujoco", "dm-control", "mcap", "foxglove-sdk", "orjson",
)

INCOMPLETE_SUFFIX = ".incomplete.mcap"
DEFAULT_BLOCK_STEPS = 16384  # steps buffered before encoding: ~1 MiB of samples, ~5 MiB of messages

# The trail (/auv/trail): a message every TRAIL_EVERY_S of simulated time (s), the path sampled every
# TRAIL_SAMPLE_S (s), twice as sparse whenever it would pass TRAIL_MAX_POINTS points: at most about
# 29 bytes a point, 7 kB a message with the grid, 14 kB per simulated second (a REMUS 100 log at
# 100 Hz holds about 40 kB per second of the other channels); the grid's lines every GRID_M (m),
# GRID_HALF_LENGTH_M along and GRID_HALF_DEPTH_M up and down around the vehicle, in the plane
# y = GRID_Y_M (m, behind the vehicle seen from -y, as the layout's camera is).
TRAIL_EVERY_S = 0.5
TRAIL_SAMPLE_S = 0.1
TRAIL_MAX_POINTS = 200
GRID_M = 1.0
GRID_HALF_LENGTH_M = 6.0
GRID_HALF_DEPTH_M = 3.0
GRID_Y_M = 1.0

NS_PER_S = 1_000_000_000
MAX_TIME_NS = 2**53  # float64 seconds stay exact to 1 ns below this (104 days)


@dataclass(frozen=True)
class LogGeometry:
    """What the 3D view draws, in metres in the hull frame (x forward, z up; MuJoCo conventions).

    ``hinge_x``, ``hinge_z``: the stern-plane hinge in the hull frame. ``trim_depth``: the depth of
    the hull frame's origin below the sea surface at trim (m, > 0), which puts the ``world`` frame's
    origin and the drawn surface at the surface; 0 for a vehicle that has no depth (the paper's hull
    on a hinge): no surface is drawn. ``plane_center_x``: the
    plane's centre along x of the ``stern_plane`` frame (0 for a hinge at mid-chord, -chord/2 for a
    hinge on the leading edge). ``pitch_axis_y`` / ``plane_axis_y``: the y component (+1 or -1) of
    the MuJoCo hinge axes of the hull pitch and of the plane, so the drawing turns the way the
    model does.
    """

    hull_length: float
    hull_diameter: float
    hinge_x: float
    hinge_z: float
    plane_chord: float
    plane_span: float
    plane_thickness: float
    plane_center_x: float = 0.0
    pitch_axis_y: float = 1.0
    plane_axis_y: float = 1.0
    trim_depth: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, require_finite(f"LogGeometry.{f.name}", getattr(self, f.name)))
        for name in ("hull_length", "hull_diameter", "plane_chord", "plane_span", "plane_thickness"):
            if getattr(self, name) <= 0.0:
                raise InputError(f"LogGeometry.{name} must be > 0 m, got {getattr(self, name)!r}")
        for name in ("pitch_axis_y", "plane_axis_y"):
            if getattr(self, name) not in (1.0, -1.0):
                raise InputError(f"LogGeometry.{name} must be +1 or -1, got {getattr(self, name)!r}")
        if self.trim_depth < 0.0:
            raise InputError(f"LogGeometry.trim_depth must be >= 0 m (0: no depth), got {self.trim_depth!r}")

    def to_metadata(self) -> dict[str, str]:
        return {f"geometry.{f.name}": repr(getattr(self, f.name)) for f in fields(self)}



def incomplete_path(path: str | os.PathLike) -> Path:
    """Where a failed run's log goes: ``run.mcap`` -> ``run.incomplete.mcap``."""
    p = Path(path)
    return p.with_name(p.name[: -len(".mcap")] + INCOMPLETE_SUFFIX)


def state_json_schema() -> dict:
    """The JSON schema of ``/auv/state`` messages."""
    descriptions = {
        "theta": "hull pitch angle",
        "theta_ref": "pitch reference",
        "q": "pitch rate",
        "delta_cmd": "stern-plane deflection commanded by the controller",
        "delta": "stern-plane deflection reached",
        "error": "theta_ref - theta",
        "theta_measured": "pitch as the controller saw it (the scenario's sensor model)",
        "q_measured": "pitch rate as the controller saw it",
        "disturbance_Nm": "external pitch moment on the hull from this time on",
        "x_m": "distance travelled along the track (world x) from the start",
        "depth_m": "depth from the trim depth, positive down",
        "speed_m_s": "speed through the water",
        "alpha": "angle of attack: of the velocity relative to the water, in the hull frame, positive with the "
                 "flow from below",
    }
    return {
        "title": STATE_SCHEMA_NAME,
        "description": "Pitch-control state and the vehicle's motion at one control step; simulated time is the "
                       "message log time",
        "type": "object",
        "properties": {
            name: {"type": "number", "description": f"{descriptions[name]} ({STATE_UNITS[name]}); null if not finite"}
            for name in STATE_FIELDS
        },
        "required": list(STATE_FIELDS),
    }



__all__ = [
    "DEFAULT_BLOCK_STEPS",
    "FORMAT_FIELDS",
    "FRAME_HULL",
    "FRAME_PLANE",
    "FRAME_WORLD",
    "GRID_HALF_DEPTH_M",
    "GRID_HALF_LENGTH_M",
    "GRID_M",
    "GRID_Y_M",
    "INCOMPLETE_SUFFIX",
    "LOG_FORMAT",
    "LogGeometry",
    "MAX_TIME_NS",
    "META_INPUTS",
    "META_LOG",
    "META_METRICS",
    "META_STATUS",
    "META_VERSIONS",
    "MOTION_FIELDS",
    "NS_PER_S",
    "STATE_FIELDS",
    "STATE_SCHEMA_NAME",
    "STATE_UNITS",
    "STATUS_COMPLETE",
    "STATUS_INCOMPLETE",
    "TOPIC_SCENE",
    "TOPIC_STATE",
    "TOPIC_TF",
    "TOPIC_TRAIL",
    "TRAIL_EVERY_S",
    "TRAIL_MAX_POINTS",
    "TRAIL_SAMPLE_S",
    "V1_STATE_FIELDS",
    "V2_STATE_FIELDS",
    "VERSIONED_PACKAGES",
    "WRITER_RECORDS",
    "incomplete_path",
    "state_json_schema",
]
