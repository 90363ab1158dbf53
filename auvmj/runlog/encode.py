"""The run log's messages encoded a block of steps at a time with numpy (see :mod:`auvmj.runlog.format`):
protobuf ``foxglove.FrameTransforms`` from a fixed byte layout, ``/auv/state`` JSON by orjson-free
templates, the one ``foxglove.SceneUpdate`` of the vehicle and the ``/auv/trail`` updates."""

from __future__ import annotations

import numpy as np

import math

from auvmj.runlog.format import (
    FRAME_HULL,
    FRAME_PLANE,
    FRAME_WORLD,
    GRID_HALF_DEPTH_M,
    GRID_HALF_LENGTH_M,
    GRID_M,
    GRID_Y_M,
    NS_PER_S,
    STATE_FIELDS,
    LogGeometry,
)


def _varints(values: np.ndarray, width: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Protobuf base-128 varints of non-negative integers below 2**(7*width): bytes and lengths."""
    v = values.astype(np.uint64)
    groups = (v[:, None] >> (np.arange(width, dtype=np.uint64) * np.uint64(7))) & np.uint64(0x7F)
    nonzero = groups != 0
    lengths = np.where(nonzero.any(axis=1), width - np.argmax(nonzero[:, ::-1], axis=1), 1)
    more = np.arange(width) < (lengths[:, None] - 1)
    return (groups | (more.astype(np.uint64) << np.uint64(7))).astype(np.uint8), lengths


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field with a payload shorter than 128 bytes."""
    assert len(payload) < 128
    return bytes([number << 3 | 2, len(payload)]) + payload


def _double_field(number: int, value: float) -> bytes:
    """A double protobuf field; empty for 0.0, which proto3 leaves out."""
    if value == 0.0:
        return b""
    return bytes([number << 3 | 1]) + np.array(value, dtype="<f8").tobytes()


# Protobuf tags of google.protobuf.Timestamp, foxglove.FrameTransform(s) and foxglove.Quaternion;
# tests/runlog/test_runlog.py decodes the result with the SDK's own descriptors.
_TAG_SECONDS = 1 << 3 | 0  # Timestamp.seconds, varint
_TAG_NANOS = 2 << 3 | 0  # Timestamp.nanos, varint
_TAG_TRANSFORM = 1 << 3 | 2  # FrameTransforms.transforms, and FrameTransform.timestamp: both field 1
_ROTATION_HEAD = bytes([5 << 3 | 2, 18, 2 << 3 | 1])  # FrameTransform.rotation, 18 bytes; Quaternion.y
_TAG_W = bytes([4 << 3 | 1])  # Quaternion.w, double


def _rotation_y(angle: np.ndarray, axis_y: float) -> tuple[np.ndarray, np.ndarray]:
    """(y, w) of the quaternion of a rotation by ``angle`` (rad) about (0, axis_y, 0)."""
    half = 0.5 * angle
    with np.errstate(invalid="ignore"):  # a non-finite angle gives a NaN quaternion, as it should
        return axis_y * np.sin(half), np.cos(half)


def _columns(data: bytes, m: int) -> np.ndarray:
    return np.broadcast_to(np.frombuffer(data, dtype=np.uint8), (m, len(data)))


def _double_columns(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(-1, 8)


def encode_transforms(time_ns: np.ndarray, theta: np.ndarray, delta: np.ndarray, geometry: LogGeometry,
                      x: np.ndarray | None = None, z: np.ndarray | None = None) -> list[bytes]:
    """One serialised ``foxglove.FrameTransforms`` per step: world -> hull (translated to ``(x, 0, z)``,
    m in the world frame; none if not given), hull -> stern_plane.

    The layout is fixed except for the timestamp's varints and which of x and z are zero (proto3
    leaves a zero out), so the steps are encoded in groups of equal layout, each group as one numpy
    byte matrix.
    """
    n = time_ns.size
    x = np.zeros(n) if x is None else np.asarray(x, dtype=np.float64)
    z = np.zeros(n) if z is None else np.asarray(z, dtype=np.float64)
    has_x, has_z = (x != 0.0), (z != 0.0)  # -0.0 is left out too, as the SDK does
    sec, nanos = np.divmod(time_ns, NS_PER_S)
    sec_bytes, sec_len = _varints(sec)
    nanos_bytes, nanos_len = _varints(nanos)
    sec_len[sec == 0] = 0  # proto3 leaves zero fields out
    nanos_len[nanos == 0] = 0
    hull_y, hull_w = _rotation_y(theta, geometry.pitch_axis_y)
    plane_y, plane_w = _rotation_y(delta, geometry.plane_axis_y)
    translation = _double_field(1, geometry.hinge_x) + _double_field(3, geometry.hinge_z)
    hull_head = _field(2, FRAME_WORLD.encode()) + _field(3, FRAME_HULL.encode())
    plane_tail = _field(2, FRAME_HULL.encode()) + _field(3, FRAME_PLANE.encode()) + _field(4, translation)
    plane_tail += _ROTATION_HEAD

    out: list[bytes] = [b""] * n
    layout = (sec_len * 8 + nanos_len) * 4 + has_x * 2 + has_z
    for key in np.unique(layout).tolist():
        rows = np.flatnonzero(layout == key)
        m = rows.size
        lengths, translated = divmod(key, 4)
        ls, ln = divmod(lengths, 8)
        tx, tz = divmod(translated, 2)
        timestamp = []
        if ls:
            timestamp += [_columns(bytes([_TAG_SECONDS]), m), sec_bytes[rows, :ls]]
        if ln:
            timestamp += [_columns(bytes([_TAG_NANOS]), m), nanos_bytes[rows, :ln]]
        ts_len = (1 + ls if ls else 0) + (1 + ln if ln else 0)
        # world -> hull: its translation, Vector3 x (field 1) and z (field 3), each only if not zero
        moved = [_columns(bytes([4 << 3 | 2, 9 * (tx + tz)]), m)]
        if tx:
            moved += [_columns(bytes([1 << 3 | 1]), m), _double_columns(x[rows])]
        if tz:
            moved += [_columns(bytes([3 << 3 | 1]), m), _double_columns(z[rows])]
        parts = []
        for head, qy, qw in ((moved, hull_y, hull_w), (None, plane_y, plane_w)):
            if head is not None:  # frames, the translation (2 + 9 bytes per coordinate), the rotation's head
                tail_len = len(hull_head) + 2 + 9 * (tx + tz) + len(_ROTATION_HEAD)
            else:
                tail_len = len(plane_tail)
            body_len = 2 + ts_len + tail_len + 8 + 1 + 8  # timestamp field, frames, translation, y, w tag, w
            assert body_len < 128  # one-byte lengths: at most 2 + 12 + 60 + 17 bytes
            parts += [_columns(bytes([_TAG_TRANSFORM, body_len, _TAG_TRANSFORM, ts_len]), m), *timestamp]
            if head is not None:
                parts += [_columns(hull_head, m), *head, _columns(_ROTATION_HEAD, m)]
            else:
                parts += [_columns(plane_tail, m)]
            parts += [_double_columns(qy[rows]), _columns(_TAG_W, m), _double_columns(qw[rows])]
        matrix = np.concatenate(parts, axis=1)
        raw, width = matrix.tobytes(), matrix.shape[1]
        for i, start in zip(rows.tolist(), range(0, m * width, width)):
            out[i] = raw[start : start + width]
    return out


_STATE_TEMPLATE = ("{" + ",".join(f'"{name}":%s' for name in STATE_FIELDS) + "}").encode()


def encode_states(columns: np.ndarray) -> list[bytes]:
    """One ``/auv/state`` JSON message per row of ``columns`` (n, len(STATE_FIELDS))."""
    import orjson

    if columns.shape[0] == 0:
        return []
    texts = [
        orjson.dumps(np.ascontiguousarray(columns[:, k]), option=orjson.OPT_SERIALIZE_NUMPY)[1:-1].split(b",")
        for k in range(columns.shape[1])
    ]
    return [_STATE_TEMPLATE % row for row in zip(*texts)]


def scene_update(geometry: LogGeometry) -> object:
    """The hull (ellipsoid, yellow) and the stern plane (box, red), each locked to its frame, forever."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Timestamp,
        Vector3,
    )

    def shape(kind, x_offset: float, size: tuple[float, float, float], rgb: tuple[float, float, float]):
        return kind(
            pose=Pose(position=Vector3(x=x_offset, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
            size=Vector3(x=size[0], y=size[1], z=size[2]),
            color=Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0),
        )

    g = geometry
    hull = shape(SpherePrimitive, 0.0, (g.hull_length, g.hull_diameter, g.hull_diameter), (0.95, 0.75, 0.1))
    plane = shape(CubePrimitive, g.plane_center_x, (g.plane_chord, g.plane_span, g.plane_thickness), (0.85, 0.2, 0.2))
    stamp = Timestamp(0, 0)
    return SceneUpdate(
        entities=[  # lifetime left at zero: the entities never expire
            SceneEntity(timestamp=stamp, frame_id=FRAME_HULL, id="hull", frame_locked=True, spheres=[hull]),
            SceneEntity(timestamp=stamp, frame_id=FRAME_PLANE, id="stern_plane", frame_locked=True, cubes=[plane]),
        ]
    )



_GRID_REACH_M = 1e7  # m from the start beyond which no grid is drawn


def trail_update(time_ns: int, xs: list[float], zs: list[float], geometry: LogGeometry) -> object:
    """The ``/auv/trail`` message at ``time_ns``: the path through the points ``(xs, 0, zs)`` (m, world
    frame; the last is where the vehicle is now), the depth grid around that last point, and the sea
    surface when the vehicle knows its depth (see :mod:`auvmj.runlog.format`)."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        Timestamp,
        Vector3,
    )

    def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0):
        return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

    def finite(v: float) -> float:
        return v if math.isfinite(v) else 0.0

    stamp = Timestamp(*divmod(int(time_ns), NS_PER_S))
    path = [Point3(x=finite(x), y=0.0, z=finite(z)) for x, z in zip(xs, zs)]
    trail = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=pose(), thickness=3.0, scale_invariant=True,
                          points=path, color=Color(r=0.1, g=0.6, b=0.95, a=1.0))
    x_now, z_now = finite(xs[-1]), finite(zs[-1])
    entities = [SceneEntity(timestamp=stamp, frame_id=FRAME_WORLD, id="trail", lines=[trail])]
    if max(abs(x_now), abs(z_now)) > _GRID_REACH_M:  # no vehicle gets there: a grid would be one line per ulp
        return SceneUpdate(entities=entities)
    x_lo = math.floor((x_now - GRID_HALF_LENGTH_M) / GRID_M) * GRID_M
    x_hi = math.ceil((x_now + GRID_HALF_LENGTH_M) / GRID_M) * GRID_M
    z_lo = math.floor((z_now - GRID_HALF_DEPTH_M) / GRID_M) * GRID_M
    z_hi = math.ceil((z_now + GRID_HALF_DEPTH_M) / GRID_M) * GRID_M
    surface = geometry.trim_depth > 0.0
    if surface:  # the world's origin is at the surface: no grid in the air
        z_hi = min(z_hi, 0.0)
        z_lo = min(z_lo, z_hi)
    lines: list = []
    for k in range(round((x_hi - x_lo) / GRID_M) + 1):  # across the track, at constant x
        x = x_lo + k * GRID_M
        lines += [Point3(x=x, y=GRID_Y_M, z=z_lo), Point3(x=x, y=GRID_Y_M, z=z_hi)]
    for k in range(round((z_hi - z_lo) / GRID_M) + 1):  # depth lines, at constant z
        z = z_lo + k * GRID_M
        lines += [Point3(x=x_lo, y=GRID_Y_M, z=z), Point3(x=x_hi, y=GRID_Y_M, z=z)]
    grid = LinePrimitive(type=LinePrimitiveLineType.LineList, pose=pose(), thickness=1.0, scale_invariant=True,
                         points=lines, color=Color(r=0.55, g=0.65, b=0.75, a=0.6))
    entities.append(SceneEntity(timestamp=stamp, frame_id=FRAME_WORLD, id="grid", lines=[grid]))
    if surface:
        plate = CubePrimitive(pose=pose((x_lo + x_hi) / 2, 0.0, 0.0),
                              size=Vector3(x=x_hi - x_lo, y=4 * GRID_Y_M, z=0.01),
                              color=Color(r=0.2, g=0.45, b=0.8, a=0.35))
        entities.append(SceneEntity(timestamp=stamp, frame_id=FRAME_WORLD, id="surface", cubes=[plate]))
    return SceneUpdate(entities=entities)
