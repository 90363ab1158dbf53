"""Logs are never corrupt and never silently replaced (auvmj/runlog/, auvmj/outputs.py): concurrent
writers, existing files, stale incomplete logs, full disks, and calibrate's model file."""

from __future__ import annotations

import logging
import os
import sys

import numpy as np
import pytest
from conftest import one_error_line, partial_files, start_cli, wait_for
from test_runlog import GEOMETRY, METADATA, synthetic_steps, write_log

from auvmj import cli
from auvmj.errors import OutputError
from auvmj.runlog.format import incomplete_path
from auvmj.runlog.read import read_run_log
from auvmj.runlog.write import RunLogWriter

# --- two writers, one path -------------------------------------------------------------------------


def test_two_concurrent_runs_on_one_log_path_leave_one_complete_log(tmp_path):
    # Two real processes, both started before either finished (both temporary files exist at once): the
    # first is held (SIGSTOP) once its temporary file exists, until the second has opened its own.
    import signal

    def run(cid: str):
        return start_cli("run", "--controller", cid, "--duration", "10", "--log", "same.mcap", "--json", cwd=tmp_path)

    first = run("pd")
    wait_for(lambda: len(partial_files(tmp_path)) == 1, "the first run to open its temporary file", first)
    first.send_signal(signal.SIGSTOP)
    try:
        second = run("i_pd")
        wait_for(lambda: len(partial_files(tmp_path)) == 2, "both runs to open their own temporary file", second)
    finally:
        first.send_signal(signal.SIGCONT)
    runs = [first, second]
    results = [p.communicate(timeout=600) for p in runs]
    for p, (out, err) in zip(runs, results):
        assert p.returncode == 0, err
        assert '"log": "same.mcap"' in out  # each run's message is true: its complete log was put there
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.mcap"]
    log = read_run_log(tmp_path / "same.mcap")  # CRCs, counts and status checked
    assert log.status == "complete" and log.steps == 10_001
    assert log.metadata["auvmj.run"]["controller"] in ("pd", "i_pd")


# --- existing files ---------------------------------------------------------------------------------


def test_run_refuses_an_existing_log_without_overwrite(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "run.mcap").write_text("someone else's file")
    args = ["run", "--controller", "pd", "--duration", "0.2", "--log", "run.mcap"]
    assert cli.main(args) == 2
    assert one_error_line(capsys.readouterr().err, "run").endswith("--log 'run.mcap' exists; use --overwrite to replace it")
    assert (tmp_path / "run.mcap").read_text() == "someone else's file"
    assert cli.main([*args, "--overwrite"]) == 0
    assert read_run_log(tmp_path / "run.mcap").status == "complete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_fidelity_replaces_the_logs_it_names_itself(tmp_path, capsys):
    args = ["fidelity", "--mode", "ideal", "--controller", "pd", "--log-dir", str(tmp_path), "--json"]
    assert cli.main(args) == 0
    first = (tmp_path / "pd_ideal.mcap").read_bytes()
    assert cli.main(args) == 0
    assert (tmp_path / "pd_ideal.mcap").read_bytes() == first  # replaced by an identical rerun
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pd_ideal.mcap"]


def test_calibrate_refuses_an_existing_model_without_overwrite(tmp_path, capsys):
    out = tmp_path / "hull.xml"
    out.write_text("<mujoco/>")
    assert cli.main(["calibrate", "--out", str(out)]) == 2
    assert "exists; use --overwrite to replace it" in one_error_line(capsys.readouterr().err, "calibrate")
    assert out.read_text() == "<mujoco/>"
    assert cli.main(["calibrate", "--out", str(out), "--overwrite"]) == 0
    assert out.read_text().rstrip().endswith("</mujoco>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hull.xml"]  # no temporary file left


def test_a_model_that_fails_its_check_is_not_left_under_the_requested_name(tmp_path, monkeypatch, capsys):
    from auvmj.commands import calibrate

    # No plant is known that the calibration misses, so the check is made impossible to pass.
    monkeypatch.setattr(calibrate, "MAX_COEFFICIENT_ERROR", -1.0)
    out = tmp_path / "hull.xml"
    assert cli.main(["calibrate", "--out", str(out)]) == 1
    side = tmp_path / "hull.failed-check.xml"
    assert not out.exists() and side.exists()
    err = capsys.readouterr().err
    assert f"kept at {side} for inspection, not written to {out}" in err


# --- stale NAME.incomplete.mcap ------------------------------------------------------------------------


def _incomplete_log(path):
    with pytest.raises(ZeroDivisionError):
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA) as log:
            log.log_step(0.0, *([0.0] * 6))
            1 / 0  # noqa: B018
    return incomplete_path(path)


def test_success_removes_only_an_auvmj_log_marked_incomplete(tmp_path):
    t, values = synthetic_steps(10)
    foreign = incomplete_path(tmp_path / "a.mcap")
    foreign.write_text("not a log")
    complete = incomplete_path(tmp_path / "b.mcap")
    write_log(complete, t, values)  # a complete auvmj log that happens to have that name
    stale = _incomplete_log(tmp_path / "c.mcap")
    for name in ("a", "b", "c"):
        write_log(tmp_path / f"{name}.mcap", t, values)
    assert foreign.read_text() == "not a log"
    assert read_run_log(complete).status == "complete"
    assert not stale.exists()


def test_a_failed_run_does_not_replace_a_foreign_file_named_like_its_incomplete_log(tmp_path):
    path = tmp_path / "run.mcap"
    foreign = incomplete_path(path)
    foreign.write_text("not a log")
    with pytest.raises(ZeroDivisionError) as caught:
        with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA):
            1 / 0  # noqa: B018
    assert foreign.read_text() == "not a log"
    assert any("exists and is not an auvmj log" in note for note in caught.value.__notes__)
    assert sorted(p.name for p in tmp_path.iterdir()) == [foreign.name]


# --- full disks --------------------------------------------------------------------------------------


def test_a_full_disk_stops_the_writer_at_the_first_failed_write(full_disk, caplog):
    path = full_disk / "run.mcap"
    t, values = synthetic_steps(200_000, seed=1)
    with caplog.at_level(logging.WARNING):
        with pytest.raises(OutputError, match=r"cannot write the log '.*run\.mcap': No space left on device"):
            with RunLogWriter(path, geometry=GEOMETRY, metadata=METADATA, block_steps=1000) as log:
                for k in range(t.size):
                    log.log_step(t[k], *values[k])
                log.finish({})
    assert k < 10_000  # stopped within a few blocks of the 64 KiB the disk holds, not at the end
    assert list(full_disk.iterdir()) == []  # nothing half-written, no temporary file
    assert not [r for r in caplog.records if r.name.startswith("foxglove")]  # no SDK warning per message


# Room for 0 to 8 kB: the SDK's first writes (header, metadata) fail. It raised "RuntimeError: FoxgloveError:
# MCAP error: I/O error" from them (exit 3) where it only logs a failed message write (4 kB and more: exit 2):
# the cause is in the buffered file's seek, which writes what it holds first.
_FSIZE_SWEEP = """
import contextlib, io, json, os, resource, signal, sys
from auvmj import cli
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG instead of killing
out = []
for limit in json.loads(sys.argv[1]):
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))  # the soft limit: raised back below
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["run", "--controller", "pd", "--duration", "0.05", "--log", "run.mcap"])
    resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    out.append([limit, code, err.getvalue(), sorted(os.listdir("."))])
print(json.dumps(out))
"""


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE behaviour is Linux's")
def test_a_file_size_limit_of_0_to_8_kb_is_one_line_and_exit_2_without_root(tmp_path):
    """EFBIG from RLIMIT_FSIZE: the fault of a full disk, to the byte, needing no mount (one process, a
    run per size)."""
    import json
    import subprocess

    limits = [0, 1000, 2048, 3000, 8192]
    done = subprocess.run([sys.executable, "-c", _FSIZE_SWEEP, json.dumps(limits)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for limit, code, stderr, left in json.loads(done.stdout):
        assert code == 2, (limit, stderr)
        assert one_error_line(stderr, "run").endswith("cannot write the log 'run.mcap': File too large"), limit
        assert left == [], (limit, left)  # no log, no temporary file


def _fill(directory, free_bytes: int) -> None:
    """Fill the file system of ``directory`` to ``free_bytes`` free."""
    st = os.statvfs(directory)
    (directory / "filler").write_bytes(b"x" * max(0, st.f_bavail * st.f_frsize - free_bytes))


@pytest.fixture(scope="module")
def earlier_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("earlier") / "run.mcap"
    assert cli.main(["run", "--controller", "pd", "--duration", "0.05", "--log", str(path)]) == 0
    return path


LAW = f"{os.path.dirname(__file__)}/../../examples/controllers.py:ScheduledPI"


@pytest.mark.parametrize(("free", "flags"), [
    (0, []), (2048, []), (4096, []), (8192, []),
    (0, ["--live", "--port", "0", "--realtime", "0"]), (0, ["--scenario-from", "EARLIER"]),
    (0, ["--controller", LAW]),
])
def test_a_disk_with_0_to_8_kb_free_is_one_line_and_exit_2(full_disk, earlier_log, capsys, free, flags):
    """A real full disk (a 64 KiB tmpfs, filled; its 4 KiB pages make 2 kB free none): `run --log`, with
    --live, --scenario-from and a Python law, each one line naming the log and the cause, and nothing left."""
    _fill(full_disk, free)
    flags = [str(earlier_log) if f == "EARLIER" else f for f in flags]
    controller = [] if "--controller" in flags or "--scenario-from" in flags else ["--controller", "pd"]
    log = full_disk / "run.mcap"
    assert cli.main(["run", *controller, "--duration", "0.05", *flags, "--log", str(log)]) == 2
    err = capsys.readouterr().err
    if "--live" in flags:  # the line that says where the view is comes first
        assert err.startswith("auvmj run: live view on ws://127.0.0.1:"), err
        err = err.split("\n", 1)[1]
    line = one_error_line(err, "run")
    assert line.endswith(f"cannot write the log {str(log)!r}: No space left on device"), line
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]  # no log, no temporary file


def test_the_log_keeps_the_permissions_of_a_plain_file(tmp_path):
    t, values = synthetic_steps(10)
    path = write_log(tmp_path / "run.mcap", t, values)
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    np.testing.assert_array_equal(read_run_log(path).theta, values[:, 0])


@pytest.mark.parametrize("where", ["run", "batch"])
def test_a_signal_just_after_the_log_file_is_created_leaves_no_file(tmp_path, monkeypatch, capsys, where):
    """SIGTERM delivered as the writer's constructor returns, its temporary file on disk: the window in
    which ``log = RunLogWriter(...)`` had been made but no ``with`` owned it yet. The real writer, the
    real signal and the CLI's handlers; only the moment is chosen. Nothing may be left."""
    import signal

    real_init = RunLogWriter.__init__

    def init_then_signal(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        assert partial_files(tmp_path)  # the file exists at this moment
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(RunLogWriter, "__init__", init_then_signal)
    monkeypatch.chdir(tmp_path)
    argv = {"run": ["run", "--controller", "pd", "--duration", "0.5", "--log", "run.mcap"],
            # fidelity writes its logs from the batched episodes' signals (write_episode_log)
            "batch": ["fidelity", "--controller", "pd", "--mode", "ideal", "--duration", "0.5", "--log-dir", "."]}
    assert cli.main(argv[where]) == 143
    assert "interrupted" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_signal_while_an_output_directory_is_probed_leaves_no_probe_file(tmp_path, monkeypatch, capsys):
    """Every output directory is probed by creating and removing a file in it; SIGTERM delivered the
    moment that file exists (the real signal and handlers, the moment chosen) must not leave it."""
    import signal
    import tempfile

    real_mkstemp = tempfile.mkstemp

    def mkstemp_then_signal(*args, **kwargs):
        made = real_mkstemp(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)
        return made

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_then_signal)
    logs = tmp_path / "logs"
    assert cli.main(["fidelity", "--controller", "pd", "--mode", "ideal", "--duration", "0.5",
                     "--log-dir", str(logs)]) == 143
    assert "interrupted" in capsys.readouterr().err
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == []
