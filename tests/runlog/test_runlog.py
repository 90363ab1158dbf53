"""The run log: exact round trip, Foxglove's schemas, determinism, atomicity, clear errors, replay."""

from __future__ import annotations

import io
import json
import math
import os
import re
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np
import pytest
from conftest import one_error_line, run_cli

from auvmj import cli
from auvmj.errors import InputError, LogFormatError
from auvmj.runlog.encode import encode_states, encode_transforms
from auvmj.runlog.format import STATE_FIELDS, LogGeometry, incomplete_path
from auvmj.runlog.read import read_run_log
from auvmj.runlog.write import RunLogWriter, check_log_path

GEOMETRY = LogGeometry(
    hull_length=1.6,
    hull_diameter=0.19,
    hinge_x=-0.72,
    hinge_z=0.015,
    plane_chord=0.09,
    plane_span=0.3,
    plane_thickness=0.012,
    plane_center_x=-0.045,
)
METADATA = {
    "auvmj.run": {
        "controller": "pd_i",
        "params": '{"K_d": -1.0, "K_i": -3.0, "K_p": -8.0}',
        "mode": "ideal",
        "amplitude_rad": "0.017453292519943295",
        "step_time_s": "0.0",
    },
    "auvmj.model": {"path": "models/pitch_rig.xml", "sha256": "0f" * 32},
    "auvmj.calibration": {"buoyancy_arm_m": "0.012", "source": "calibrate 2026-01-01"},
}
LAYOUT = Path(__file__).resolve().parents[2] / "layouts" / "auvmj_layout.json"


def synthetic_steps(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Times (s, 1 ms apart) and (n, 6) state values spanning many magnitudes, with awkward floats."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    values = rng.normal(size=(n, len(STATE_FIELDS))) * 10.0 ** rng.uniform(-12, 3, size=(n, len(STATE_FIELDS)))
    specials = [0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1e300, 0.1, 1 / 3, 2.0**-1074 * 3]
    values.flat[: len(specials)] = specials
    return t, values


def write_log(path: Path, t, values, *, metrics=None, block_steps=1000, metadata=METADATA) -> Path:
    with RunLogWriter(path, geometry=GEOMETRY, metadata=metadata, block_steps=block_steps) as log:
        for k in range(len(t)):
            log.log_step(t[k], *values[k])
        return log.finish({"overshoot_pct": 12.5, "settled": True} if metrics is None else metrics)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    t, values = synthetic_steps(300)
    return write_log(tmp_path_factory.mktemp("small") / "run.mcap", t, values)


# --- round trip -------------------------------------------------------------------------------


def test_round_trip_is_exact_float_for_float(tmp_path):
    t, values = synthetic_steps(2500)  # three blocks of 1000 and a partial one
    metrics = {"overshoot_pct": 1.2345678901234567, "settling_time_s": None, "settled": False, "n": 3, "x": math.nan}
    path = write_log(tmp_path / "run.mcap", t, values, metrics=metrics)
    log = read_run_log(path)

    assert log.status == "complete" and log.failure == "" and log.steps == 2500
    assert log.time_ns.dtype == np.int64
    np.testing.assert_array_equal(log.time_ns, np.arange(2500, dtype=np.int64) * 1_000_000)
    np.testing.assert_array_equal(log.time_s, log.time_ns / 1e9)
    for k, name in enumerate(STATE_FIELDS):
        # bit for bit, so -0.0 and subnormals count too
        np.testing.assert_array_equal(log.signal(name).view(np.int64), values[:, k].view(np.int64), err_msg=name)
    for name, record in METADATA.items():
        assert log.metadata[name] == record
    assert {k: v for k, v in log.metrics.items() if k != "x"} == {k: v for k, v in metrics.items() if k != "x"}
    assert math.isnan(log.metrics["x"])


def test_state_numbers_are_exact_for_random_bit_patterns():
    # 180,000 random doubles (the 20,000 messages of nine fields this test had before format 3's thirteen)
    bits = np.random.default_rng(7).integers(0, 2**63, size=(180_000 // len(STATE_FIELDS), len(STATE_FIELDS)),
                                             dtype=np.int64)
    bits[::2] |= np.int64(-(2**63))  # negative numbers too
    values = bits.view(np.float64)
    values[~np.isfinite(values)] = 1.5
    decoded = np.array([[json.loads(m)[name] for name in STATE_FIELDS] for m in encode_states(values)])
    np.testing.assert_array_equal(decoded.view(np.int64), values.view(np.int64))


def test_non_finite_values_read_back_as_nan(tmp_path):
    values = np.array([[math.inf, -math.inf, math.nan, 1.0, 2.0, 3.0]] * 3)
    log = read_run_log(write_log(tmp_path / "run.mcap", np.arange(3) * 0.01, values))
    assert np.isnan(log.theta).all() and np.isnan(log.theta_ref).all() and np.isnan(log.q).all()
    np.testing.assert_array_equal(log.error, [3.0, 3.0, 3.0])


def test_times_are_simulated_nanoseconds_in_log_and_publish_time(small_log):
    from mcap.reader import make_reader

    with open(small_log, "rb") as f:
        messages = list(make_reader(f).iter_messages())
    state_times = [m.log_time for _, c, m in messages if c.topic == "/auv/state"]
    assert state_times == [k * 1_000_000 for k in range(300)]
    assert all(m.publish_time == m.log_time for _, _, m in messages)


# --- Foxglove schemas and messages ------------------------------------------------------------


def test_channels_use_foxglove_schemas_and_a_json_schema(small_log):
    from foxglove.messages import FrameTransforms, SceneUpdate
    from mcap.reader import make_reader

    with open(small_log, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    assert set(channels) == {"/tf", "/auv/scene", "/auv/state", "/auv/trail"}
    tf_channel, tf_schema = channels["/tf"]
    assert (tf_channel.message_encoding, tf_schema.name, tf_schema.encoding) == (
        "protobuf", "foxglove.FrameTransforms", "protobuf",
    )
    assert tf_schema.data == FrameTransforms.get_schema().data
    scene_channel, scene_schema = channels["/auv/scene"]
    assert (scene_channel.message_encoding, scene_schema.name) == ("protobuf", "foxglove.SceneUpdate")
    assert scene_schema.data == SceneUpdate.get_schema().data
    trail_channel, trail_schema = channels["/auv/trail"]
    assert (trail_channel.message_encoding, trail_schema.name) == ("protobuf", "foxglove.SceneUpdate")
    state_channel, state_schema = channels["/auv/state"]
    assert (state_channel.message_encoding, state_schema.encoding) == ("json", "jsonschema")
    schema = json.loads(state_schema.data)
    assert schema["type"] == "object" and list(schema["properties"]) == list(STATE_FIELDS)
    assert all(p["type"] == "number" for p in schema["properties"].values())


def _frame_transforms_class():
    from foxglove.messages import FrameTransforms
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(FrameTransforms.get_schema().data).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.FrameTransforms"))


def test_transforms_equal_the_sdks_own_encoding():
    """Each hand-laid protobuf message decodes to the same message as the SDK's encoder makes."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

    time_ns = np.array([0, 1, 127, 128, 999_999_999, 10**9, 10**9 + 1, 127 * 10**9, 128 * 10**9 + 5, 4 * 10**15])
    theta = np.linspace(-0.5, 0.5, time_ns.size)
    delta = np.linspace(0.4, -0.4, time_ns.size)
    delta[3] = 0.0
    # the hull's translation (version 3): zero, -0.0 (both left out, as proto3 does), large, NaN, each of x and z
    x = np.array([0.0, 1.5, -0.0, 0.0, 1e300, 2.0, math.nan, 0.0, -3.25, 7.0])
    z = np.array([0.0, 0.0, -5.0, -0.0, -1e-300, -0.0, 0.5, math.nan, 0.0, -12.0])
    geometry = LogGeometry(**{**GEOMETRY.__dict__, "pitch_axis_y": -1.0})
    decoded = _frame_transforms_class()
    for k, data in enumerate(encode_transforms(time_ns, theta, delta, geometry, x, z)):
        ts = Timestamp(int(time_ns[k] // 10**9), int(time_ns[k] % 10**9))
        hull_y, plane_y = -np.sin(0.5 * theta[k]), np.sin(0.5 * delta[k])
        sdk = FrameTransforms(
            transforms=[
                FrameTransform(
                    timestamp=ts, parent_frame_id="world", child_frame_id="hull",
                    translation=Vector3(x=float(x[k]), y=0.0, z=float(z[k])),
                    rotation=Quaternion(x=0.0, y=float(hull_y), z=0.0, w=float(np.cos(0.5 * theta[k]))),
                ),
                FrameTransform(
                    timestamp=ts, parent_frame_id="hull", child_frame_id="stern_plane",
                    translation=Vector3(x=GEOMETRY.hinge_x, y=0.0, z=GEOMETRY.hinge_z),
                    rotation=Quaternion(x=0.0, y=float(plane_y), z=0.0, w=float(np.cos(0.5 * delta[k]))),
                ),
            ]
        ).encode()
        ours, theirs = decoded.FromString(data), decoded.FromString(sdk)
        if math.isnan(x[k]) or math.isnan(z[k]):  # NaN != NaN: compare the bytes of the translation
            mine, sdks = ours.transforms[0].translation, theirs.transforms[0].translation
            assert mine.SerializeToString() == sdks.SerializeToString()
            ours.transforms[0].ClearField("translation")
            theirs.transforms[0].ClearField("translation")
        assert ours == theirs, f"step {k}, t = {time_ns[k]} ns"
    assert encode_transforms(time_ns, theta, delta, geometry) == encode_transforms(  # no translation: (0, 0)
        time_ns, theta, delta, geometry, np.zeros(time_ns.size), np.zeros(time_ns.size))


def test_scene_has_hull_and_plane_once_at_time_zero_forever(small_log):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(small_log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        scenes = list(reader.iter_decoded_messages(topics=["/auv/scene"]))
    assert len(scenes) == 1
    _, _, message, scene = scenes[0]
    assert message.log_time == 0
    entities = {e.id: e for e in scene.entities}
    hull, plane = entities["hull"], entities["stern_plane"]
    assert (hull.frame_id, plane.frame_id) == ("hull", "stern_plane")
    assert hull.frame_locked and plane.frame_locked
    assert hull.lifetime.seconds == 0 and hull.lifetime.nanos == 0  # 0 = forever
    size = hull.spheres[0].size
    assert (size.x, size.y, size.z) == (GEOMETRY.hull_length, GEOMETRY.hull_diameter, GEOMETRY.hull_diameter)
    cube = plane.cubes[0]
    assert (cube.size.x, cube.size.y, cube.size.z) == (
        GEOMETRY.plane_chord, GEOMETRY.plane_span, GEOMETRY.plane_thickness,
    )
    assert cube.pose.position.x == GEOMETRY.plane_center_x


def _trail_messages(path: Path) -> list:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, scene) for _, _, m, scene in reader.iter_decoded_messages(topics=["/auv/trail"])]


@pytest.mark.parametrize("trim_depth", [0.0, 5.0])
def test_the_trail_is_the_path_so_far_with_a_grid_and_the_surface_when_the_depth_is_known(tmp_path, trim_depth):
    """25 s at 100 Hz of a vehicle at 1.5 m/s weaving 0.5 m in depth: a trail message at t = 0, every
    0.5 s and at the end, each the whole path so far (the latest is all a viewer that seeks needs), sampled
    every 0.1 s until 200 points, then every 0.2 s; the transforms carry the same positions."""
    from auvmj.runlog.format import GRID_M, GRID_Y_M, TRAIL_MAX_POINTS

    t = np.arange(2501) * 0.01
    t[-1] = 25.003  # a last step off the 0.5 s grid: the trail still ends there
    x, depth = 1.5 * t, 0.5 * np.sin(0.4 * t)
    values = np.zeros((t.size, len(STATE_FIELDS)))
    values[:, STATE_FIELDS.index("x_m")], values[:, STATE_FIELDS.index("depth_m")] = x, depth
    geometry = LogGeometry(**{**GEOMETRY.__dict__, "trim_depth": trim_depth})
    with RunLogWriter(tmp_path / "run.mcap", geometry=geometry, metadata=METADATA, block_steps=333) as log:
        for k in range(t.size):
            log.log_step(t[k], *values[k])
        path = log.finish({})
    trails = _trail_messages(path)
    times = [ns for ns, _ in trails]
    assert times == [k * 500_000_000 for k in range(50)] + [25_003_000_000]  # the last: the first step after 25 s
    z = -(trim_depth + depth)  # world z (up); the world's origin at the surface when it is known
    for ns, scene in trails:
        entities = {e.id: e for e in scene.entities}
        assert set(entities) == ({"trail", "grid", "surface"} if trim_depth else {"trail", "grid"})
        assert all(e.frame_id == "world" and not e.frame_locked for e in entities.values())
        points = [(p.x, p.y, p.z) for p in entities["trail"].lines[0].points]
        now = int(np.flatnonzero(np.rint(t * 1e9) == ns)[0])
        assert points[-1] == (x[now], 0.0, z[now])  # ends where the vehicle is
        assert len(points) <= TRAIL_MAX_POINTS + 1
        every = 10 if ns < 20_000_000_000 else 20  # steps between samples: at 20 s the 201st sample halves them
        steps = [k for k in range(0, now + 1, every)]
        steps += [] if steps[-1] == now else [now]
        assert points == [(x[k], 0.0, z[k]) for k in steps], ns
        grid = [(p.x, p.y, p.z) for p in entities["grid"].lines[0].points]
        assert all(gy == GRID_Y_M for _, gy, _ in grid)
        xs, zs = {gx for gx, _, _ in grid}, {gz for _, _, gz in grid}
        assert min(xs) <= x[now] - 5 and max(xs) >= x[now] + 5 and min(zs) <= z[now] - 2
        assert all(v / GRID_M == round(v / GRID_M) for v in xs | zs)  # fixed in the world, not in the vehicle
        if trim_depth:
            assert max(zs) <= 0.0  # no grid in the air
            assert entities["surface"].cubes[0].pose.position.z == 0.0
        else:
            assert max(zs) >= z[now] + 2
    log = read_run_log(path)
    np.testing.assert_array_equal(log.x_m, x)
    np.testing.assert_array_equal(log.depth_m, depth)
    # a writer not given the motion: still at the start, speed and angle of attack unknown (null, read as NaN)
    with RunLogWriter(tmp_path / "still.mcap", geometry=geometry, metadata=METADATA) as still:
        still.log_step(0.0, *([0.1] * 6))
        log = read_run_log(still.finish({}))
    assert (log.x_m[0], log.depth_m[0]) == (0.0, 0.0) and np.isnan(log.speed_m_s[0]) and np.isnan(log.alpha[0])


def test_metadata_records_in_a_fixed_order_with_versions(small_log):
    log = read_run_log(small_log)
    assert list(log.metadata) == [
        "auvmj.log", "auvmj.versions", "auvmj.calibration", "auvmj.model", "auvmj.run", "auvmj.metrics",
        "auvmj.status",
    ]
    assert log.metadata["auvmj.log"]["format"] == "auvmj-runlog/3"
    assert log.metadata["auvmj.log"]["geometry.hinge_x"] == repr(GEOMETRY.hinge_x)
    versions = log.metadata["auvmj.versions"]
    assert versions["numpy"] == importlib_metadata.version("numpy")
    assert versions["foxglove-sdk"] == importlib_metadata.version("foxglove-sdk")
    assert log.metadata["auvmj.status"] == {"end_time_ns": "299000000", "status": "complete", "steps": "300"}


def test_identical_inputs_give_byte_identical_files(tmp_path):
    t, values = synthetic_steps(1200, seed=3)
    a = write_log(tmp_path / "a.mcap", t, values, block_steps=500)
    b = write_log(tmp_path / "b.mcap", t, values, block_steps=500)
    assert a.read_bytes() == b.read_bytes()
    c = write_log(tmp_path / "c.mcap", t, values, block_steps=700)  # blocks only batch the work
    assert a.read_bytes() == c.read_bytes()


# --- atomicity and failures -------------------------------------------------------------------


def test_keyboard_interrupt_leaves_no_file(tmp_path):
    path = tmp_path / "run.mcap"
    t, values = synthetic_steps(1500)
    with pytest.raises(KeyboardInterrupt):
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA, block_steps=1000) as log:
            for k in range(1500):
                log.log_step(t[k], *values[k])
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_other_exception_leaves_a_readable_log_marked_incomplete(tmp_path):
    path = tmp_path / "run.mcap"
    t, values = synthetic_steps(1500)
    with pytest.raises(ValueError, match="diverged at step 1500") as caught:
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA, block_steps=1000) as log:
            for k in range(1500):
                log.log_step(t[k], *values[k])
            raise ValueError("diverged at step 1500")
    target = incomplete_path(path)
    assert target.name == "run.incomplete.mcap"
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]
    assert any(str(target) in note for note in caught.value.__notes__)
    log = read_run_log(target)
    assert log.status == "incomplete" and log.failure == "ValueError: diverged at step 1500"
    assert log.steps == 1500 and log.metrics == {}
    np.testing.assert_array_equal(log.theta, values[:, 0])
    assert log.metadata["auvmj.run"] == METADATA["auvmj.run"]


def test_leaving_without_finish_is_an_error_and_marks_the_log_incomplete(tmp_path):
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="finish"):
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA) as log:
            log.log_step(0.0, *([0.0] * 6))
    assert not path.exists()
    assert read_run_log(incomplete_path(path)).status == "incomplete"


def test_success_removes_a_stale_incomplete_log(tmp_path):
    path = tmp_path / "run.mcap"
    with pytest.raises(ZeroDivisionError):
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA):
            1 / 0  # noqa: B018
    assert incomplete_path(path).exists()
    t, values = synthetic_steps(10)
    write_log(path, t, values)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_time_going_backwards_is_refused_and_the_log_kept_incomplete(tmp_path):
    path = tmp_path / "run.mcap"
    with pytest.raises(InputError, match=r"must not decrease; step 2 has t = 0\.001 s after 0\.002 s"):
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA) as log:
            for t in (0.0, 0.002, 0.001):
                log.log_step(t, *([0.0] * 6))
            log.finish({})
    assert read_run_log(incomplete_path(path)).status == "incomplete"


@pytest.mark.parametrize(
    ("make_path", "message"),
    [
        (lambda d: d / "missing" / "run.mcap", "does not exist"),
        (lambda d: d, "must end in .mcap"),
        (lambda d: d / "run.txt", "must end in .mcap"),
        (lambda d: (d / "dir.mcap").mkdir() or d / "dir.mcap", "is a directory"),
        (lambda d: (d / "file").write_text("x") and d / "file" / "run.mcap", "is a file, not a directory"),
    ],
)
def test_unusable_log_paths_fail_before_anything_is_written(tmp_path, make_path, message):
    path = make_path(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(InputError, match=message):
        check_log_path(path)
    with pytest.raises(InputError, match=message):
        RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA)
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write to a read-only directory")
def test_read_only_directory_fails_early(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(InputError, match="cannot create files in"):
            check_log_path(locked / "run.mcap")
    finally:
        locked.chmod(0o700)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs Linux /proc, where no file can be created")
def test_unwritable_directory_fails_early_even_for_root():
    with pytest.raises(InputError, match="cannot create files in '/proc'"):
        check_log_path("/proc/auvmj-test.mcap")


@pytest.mark.parametrize(
    ("metadata", "message"),
    [
        ({"auvmj.status": {"a": "b"}}, "written by the run log itself"),
        ({"auvmj.run": {"amplitude_rad": 0.01}}, "keys and values must be strings"),
        ({"auvmj.run": "x"}, "must be a mapping"),
    ],
)
def test_bad_metadata_is_refused(tmp_path, metadata, message):
    with pytest.raises(InputError, match=message):
        RunLogWriter(tmp_path / "run.mcap", geometry=GEOMETRY, metadata=metadata)
    assert list(tmp_path.iterdir()) == []


def test_bad_geometry_is_refused():
    with pytest.raises(InputError, match="plane_chord must be > 0 m"):
        LogGeometry(**{**GEOMETRY.__dict__, "plane_chord": 0.0})
    with pytest.raises(InputError, match=r"pitch_axis_y must be \+1 or -1"):
        LogGeometry(**{**GEOMETRY.__dict__, "pitch_axis_y": 0.5})


# --- reading damaged and foreign files --------------------------------------------------------


def _assert_clear_error(path: Path, *fragments: str) -> str:
    with pytest.raises(LogFormatError) as caught:
        read_run_log(path)
    text = str(caught.value)
    assert str(path) in text
    assert any(f in text for f in fragments), text
    return text


def test_truncated_files_give_a_clear_error(small_log, tmp_path):
    data = small_log.read_bytes()
    cuts = sorted({*np.linspace(1, len(data) - 1, 60).astype(int).tolist(), 8, 9, len(data) - 8, len(data) - 37})
    for cut in cuts:
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        _assert_clear_error(path, "truncated", "not an MCAP file")


def test_flipped_bytes_give_a_clear_error(small_log, tmp_path):
    data = small_log.read_bytes()
    positions = sorted({*np.linspace(0, len(data) - 1, 80).astype(int).tolist(), len(data) - 30, len(data) - 20})
    for position in positions:
        damaged = bytearray(data)
        damaged[position] ^= 0x5A
        path = tmp_path / f"flip{position}.mcap"
        path.write_bytes(bytes(damaged))
        _assert_clear_error(path, "corrupt", "truncated", "not an MCAP file")


def test_empty_text_missing_and_directory_paths(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    _assert_clear_error(empty, "is empty")
    text = tmp_path / "notes.mcap"
    text.write_text("theta,theta_ref\n0.1,0.2\n")
    _assert_clear_error(text, "not an MCAP file")
    with pytest.raises(InputError, match="does not exist"):
        read_run_log(tmp_path / "missing.mcap")
    with pytest.raises(InputError, match="is a directory"):
        read_run_log(tmp_path)


def _foreign_mcap(path: Path, records: dict[str, dict[str, str]], *, data_crc: bool = True) -> Path:
    """A valid MCAP written by the mcap library itself, with only the given metadata records."""
    from mcap.writer import Writer

    buffer = io.BytesIO()
    writer = Writer(buffer, enable_data_crcs=data_crc)
    writer.start()
    for name, record in records.items():
        writer.add_metadata(name, record)
    writer.finish()
    path.write_bytes(buffer.getvalue())
    return path


def test_valid_mcap_files_that_are_not_auvmj_logs(tmp_path):
    plain = _foreign_mcap(tmp_path / "plain.mcap", {"robot": {"name": "x"}})
    _assert_clear_error(plain, "is not an auvmj run log")
    no_crc = _foreign_mcap(tmp_path / "nocrc.mcap", {}, data_crc=False)
    _assert_clear_error(no_crc, "no data section CRC")
    log_record = {"format": "auvmj-runlog/1"}
    unfinished = _foreign_mcap(tmp_path / "unfinished.mcap", {"auvmj.log": log_record})
    _assert_clear_error(unfinished, "has no 'auvmj.status'")
    claims = _foreign_mcap(
        tmp_path / "claims.mcap", {"auvmj.log": log_record, "auvmj.status": {"status": "complete", "steps": "5"}}
    )
    _assert_clear_error(claims, "records 5 steps but has no /auv/state channel")
    newer = _foreign_mcap(tmp_path / "newer.mcap", {"auvmj.log": {"format": "auvmj-runlog/9"}})
    _assert_clear_error(newer, "has log format 'auvmj-runlog/9'")


# --- the Foxglove layout ----------------------------------------------------------------------


def _panel_keys(config_class) -> set[str]:
    return set(config_class()._to_dict())  # the app's camelCase keys, from the SDK's layout types


def test_layout_file_shows_the_logged_topics_with_known_panel_settings():
    import foxglove.layouts as fl

    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    three = [cfg for pid, cfg in panels.items() if pid.startswith("3D!")]
    plots = {pid: cfg for pid, cfg in panels.items() if pid.startswith("Plot!")}
    assert len(three) == 1 and len(plots) == 4
    assert set(three[0]) - {"foxglovePanelTitle"} <= _panel_keys(fl.ThreeDeeConfig)
    assert all(three[0]["topics"][topic]["visible"] is True for topic in ("/tf", "/auv/scene", "/auv/trail"))
    # the camera goes with the vehicle (not its pitch) through the fixed world, where the trail and grid are
    follow = (three[0]["followTf"], three[0]["followMode"], three[0]["fixedFrame"])
    assert follow == ("hull", "follow-position", "world")
    plotted = []
    for cfg in plots.values():
        assert set(cfg) - {"foxglovePanelTitle"} <= _panel_keys(fl.PlotConfig)
        for series in cfg["paths"]:
            assert set(series) <= set(fl.PlotSeries()._to_dict())
            topic, _, name = series["value"].rpartition(".")
            assert topic == "/auv/state" and name in STATE_FIELDS
            plotted.append(name)
    assert sorted(plotted) == ["alpha", "delta", "delta_cmd", "depth_m", "speed_m_s", "theta", "theta_ref"]


def test_layout_does_not_rely_on_what_open_source_viewers_ignore():
    """Lichtblick 1.10 and Foxglove Studio 1.48 ignore lineStyle and the axis labels, and draw frame
    labels 0.2 m tall by default (wider than the 0.7 m hull): distinct colours, units in the series
    labels, small labels, and world (which shares the hull's origin) not drawn over hull."""
    import foxglove.layouts as fl

    panels = json.loads(LAYOUT.read_text())["configById"]
    (three,) = [cfg for pid, cfg in panels.items() if pid.startswith("3D!")]
    frames = three["scene"]["transforms"]
    assert set(frames) <= _panel_keys(fl.BaseRendererTransforms)
    assert frames["labelSize"] <= 0.05  # m, against the 0.05 m chord and the 0.19 m hull diameter
    assert set(three["transforms"]) == {"frame:world"} and three["transforms"]["frame:world"]["visible"] is False
    assert set(three["transforms"]["frame:world"]) <= _panel_keys(fl.BaseRendererLayerSettingsTransform)
    colours = []
    for pid, cfg in panels.items():
        if not pid.startswith("Plot!"):
            continue
        assert not {"xAxisLabel", "yAxisLabel"} & set(cfg), pid
        for series in cfg["paths"]:
            unit = {"depth_m": "(m)", "speed_m_s": "(m/s)"}.get(series["value"].rpartition(".")[2], "(rad)")
            assert "lineStyle" not in series and series["label"].endswith(unit), series
            colours.append(series["color"])
    assert len(set(colours)) == len(colours) == 7


# --- auvmj replay -----------------------------------------------------------------------------


def _step_response_log(path: Path, *, run_record: dict[str, str] | None = None) -> tuple[Path, dict]:
    metrics_module = pytest.importorskip("auvmj.linear.metrics", reason="auvmj.linear.metrics is not importable")
    amplitude = 0.017453292519943295
    t = np.arange(4001) * 1e-3
    theta = amplitude * (1.0 - np.exp(-t / 0.4) * np.cos(6.0 * t))
    delta_cmd = -8.7 * theta + 0.01 * np.exp(-t)
    values = np.column_stack([theta, np.full_like(t, amplitude), np.gradient(theta, t), delta_cmd, delta_cmd,
                              amplitude - theta])
    stored = metrics_module.signal_metrics(t, theta, amplitude=amplitude, u=delta_cmd, t_step=0.0).to_dict()
    metadata = {**METADATA, "auvmj.run": run_record or METADATA["auvmj.run"]}
    return write_log(path, t, values, metrics=stored, metadata=metadata), stored


def test_replay_json_recomputes_the_stored_metrics(tmp_path, capsys):
    path, stored = _step_response_log(tmp_path / "run.mcap")
    assert cli.main(["replay", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["path"] == str(path) and out["status"] == "complete"
    assert set(out["stored"]) == set(stored) == set(out["recomputed"])
    for name, value in stored.items():
        if isinstance(value, float):
            assert out["stored"][name] == value
            assert out["recomputed"][name] == pytest.approx(value, rel=1e-9, abs=1e-15), name
        else:
            assert out["stored"][name] == out["recomputed"][name] == value


def test_replay_of_a_run_recomputes_every_stored_figure_under_its_own_name(tmp_path, capsys):
    # A run stores the step metrics' window_s and the tracking figures' tracking_window_s; replay
    # recomputed both into one window_s, the tracking one over the step one. Ideal mode logs every
    # physics step, so every figure comes back as stored.
    log = tmp_path / "run.mcap"
    assert cli.main(["run", "--controller", "pd_i", "--duration", "5", "--log", str(log)]) == 0
    capsys.readouterr()
    assert cli.main(["replay", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    stored, recomputed = out["stored"], out["recomputed"]
    assert set(recomputed) == set(stored)
    assert stored["window_s"] == pytest.approx(5.0) and stored["tracking_window_s"] == pytest.approx(3.0)
    for name in ("window_s", "tracking_window_s", "overshoot_pct", "settling_time_s", "rms_error_deg"):
        assert recomputed[name] == pytest.approx(stored[name], rel=1e-9), name


def test_replay_report_shows_stored_beside_recomputed(tmp_path, capsys):
    path, stored = _step_response_log(tmp_path / "run.mcap")
    assert cli.main(["replay", str(path)]) == 0
    out = capsys.readouterr().out
    assert "stored" in out and "recomputed" in out and "complete, 4001 steps" in out
    row = next(line for line in out.splitlines() if line.startswith("overshoot_pct"))
    assert row.split()[1] == row.split()[2] == f"{stored['overshoot_pct']:.6g}"


def test_replay_errors_are_one_line_messages(tmp_path, capsys):
    no_amplitude = {k: v for k, v in METADATA["auvmj.run"].items() if k != "amplitude_rad"}
    path, _ = _step_response_log(tmp_path / "run.mcap", run_record=no_amplitude)
    assert cli.main(["replay", str(path)]) == 2
    assert "no 'amplitude_rad' in its 'auvmj.run'" in capsys.readouterr().err
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(path.read_bytes()[:-100])
    assert cli.main(["replay", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("auvmj replay: error: ") and "truncated" in err and "Traceback" not in err


@pytest.mark.parametrize("edit, message", [
    ({"reference_kind": "zigzag"}, "reference_kind = 'zigzag' is not one of step"),
    ({"step_time_s": "-5"}, "step_time_s = -5.0, amplitude_rad = .*a step starts at t >= 0"),
])
def test_replay_refuses_run_metadata_it_cannot_honour(tmp_path, edit, message):
    """An edited log whose step starts before the run or whose reference kind is unknown is refused in one
    line, not reported with figures computed from a guess (issue 19)."""
    t, values = synthetic_steps(50)
    metadata = {**METADATA, "auvmj.run": {**METADATA["auvmj.run"], **edit}}
    path = write_log(tmp_path / "edited.mcap", t, values, metadata=metadata)
    result = run_cli("replay", str(path), cwd=tmp_path)
    assert result.returncode == 2
    assert re.search(message, one_error_line(result.stderr, "replay")), result.stderr
