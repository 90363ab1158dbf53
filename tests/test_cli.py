"""The one error policy of every command (auvmj/cli.py), through the real CLI in subprocesses:
exit statuses, one-line messages, signals, standard output that breaks, output paths checked first.
Cases about exit codes alone call :func:`auvmj.cli.main` in-process (the same function the
executable runs), to keep the suite fast."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CLI, one_error_line, partial_files, run_cli, start_cli, wait_for

from auvmj import cli

SPEC = Path(__file__).resolve().parents[2] / "campaigns" / "servo_sensitivity.toml"

# --- exit statuses and one-line errors -------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["fidelity", "--bogus"], "--bogus"),
        (["run", "--controller", "pd", "--num", "1"], "--num 1"),  # a flag of another command
        (["plot", "run.mcap"], "run.mcap"),
        (["replay", "a.mcap", "b.mcap"], "b.mcap"),
    ],
)
def test_an_unknown_argument_is_refused_by_its_command(args, extra, capsys):
    # Under the command's own usage and name, as every other usage error is, not under auvmj's.
    with pytest.raises(SystemExit) as stop:
        cli.main(args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: auvmj {args[0]} "), err
    assert err.rstrip().splitlines()[-1] == f"auvmj {args[0]}: error: unrecognized arguments: {extra}"


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["tune", "--seed=-1"], "--seed must be an integer from 0 to 4294967295"),
        (["tune", "--seed", "4294967296"], "--seed must be an integer from 0 to 4294967295"),
        (["tune", "--den", "1", "10.6", "1e300"], "--den: a0 = 1e+300 is beyond"),
        (["tune", "--json", "--controller", "i_pd", "--den", "1", "10.6", "40"], "complex: no real pole to cancel"),
        (["table", "--num", "1e300"], "--num: b = 1e+300 is beyond"),
        # past the linear stability check (which refuses them too), the sampled controller refuses them
        (["run", "--controller", "pd_i", "--set", "pd_i.K_i=1e308", "--duration", "0.1", "--allow-unstable"],
         "pd_i.K_i = 1e+308: PD-I controller"),
        (["run", "--controller", "pd", "--set", "pd.K_pc=1e308", "--duration", "0.1", "--allow-unstable"],
         "overflow float64"),
        (["run", "--controller", "pd_i", "--set", "pd_i.K_i=1e308", "--duration", "0.1"], "polynomial overflows double precision"),
        # fidelity has no --allow-unstable: it names the command that has, not the Python keyword
        (["fidelity", "--controller", "tf", "--tf-num", "0", "1e-9", "--tf-den", "1", "0", "--no-logs"],
         "not in the left half-plane); auvmj run --allow-unstable runs it anyway"),
    ],
)
def test_bad_numbers_are_one_line_and_exit_2(args, expected, capsys):
    assert cli.main(args) == 2
    assert expected in one_error_line(capsys.readouterr().err, args[0])


@pytest.mark.parametrize("physical", [[], ["--on", "realistic"]])
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--amplitude", "nan"], "--amplitude must be finite, got nan"),
        (["--max-deflection", "nan"], "--max-deflection must be finite, got nan"),
        (["--max-deflection", "-1"], "--max-deflection -1: expected a"),
        (["--bound", "i_1st.K_i=5:1"], "--bound 'i_1st.K_i=5:1': expected LO < HI"),
        (["--bound", "i_1st.K_i=-inf:-1"], "--bound 'i_1st.K_i=-inf:-1': LO and HI must be finite numbers"),
        (["--bound", "i_1st.z=1:2"], "--bound i_1st.z: i_1st has no tunable parameter 'z'; tunable: K_i, p"),
    ],
)
def test_tune_names_the_flag_before_any_tuning(physical, args, expected, capsys):
    # One line (no "[1/1] tuning ..." progress first) naming the flag as typed, for either tuner.
    assert cli.main(["tune", "--controller", "i_1st", *physical, *args]) == 2
    assert expected in one_error_line(capsys.readouterr().err, "tune")


_CRASH = (
    "import sys; from auvmj import cli; from auvmj.commands import table\n"
    "def broken(args):\n    raise ZeroDivisionError('a bug\\non two lines')\n"
    "table.run = broken\nsys.exit(cli.main(['table']))\n"
)


@pytest.mark.parametrize(("args", "flag"), [
    (["run", "--scenario", ""], "--scenario"),
    (["run", "--scenario-from", " "], "--scenario-from"),
    (["replay", ""], "PATH"),
    (["campaign", "", "--out", "x"], "SPEC"),
    (["tune", "--on", "ideal", "--robust", ""], "--robust"),
])
def test_an_empty_input_path_names_its_flag_not_the_working_directory(args, flag, capsys):
    # `--scenario ''` said "scenario '.' is a directory" (Path("") is "."): now a usage error naming it
    with pytest.raises(SystemExit) as stop:
        cli.main(args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.rstrip().splitlines()[-1] == f"auvmj {args[0]}: error: argument {flag}: is an empty path: expected a file"


def test_an_unexpected_exception_is_one_line_and_exit_3(tmp_path):
    # A bug is injected into a real command: no command has a known one to test against.
    env = {k: v for k, v in os.environ.items() if k != "AUVMJ_DEBUG"}
    done = subprocess.run([sys.executable, "-c", _CRASH], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert done.returncode == 3
    assert done.stderr == (
        "auvmj: internal error: ZeroDivisionError: a bug on two lines (AUVMJ_DEBUG=1 shows the traceback)\n"
    )
    debug = subprocess.run([sys.executable, "-c", _CRASH], capture_output=True, text=True, cwd=tmp_path,
                           env={**env, "AUVMJ_DEBUG": "1"})
    assert debug.returncode == 3
    assert "Traceback (most recent call last)" in debug.stderr and "in broken" in debug.stderr
    assert debug.stderr.rstrip().endswith("(AUVMJ_DEBUG=1 shows the traceback)")


# --- streams -------------------------------------------------------------------------------------


def test_a_closed_pipe_ends_quietly(tmp_path):
    # `auvmj table --json | head -0`: the reader is gone before the first write.
    p = subprocess.Popen([*CLI, "table", "--json"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 128 + signal.SIGPIPE
    assert err == b""  # no message, no "Exception ignored ... BrokenPipeError" at exit


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("args", [["table"], ["table", "--json"]])
def test_a_full_output_device_is_one_line_and_exit_2(tmp_path, args):
    with open("/dev/full", "w") as full:
        done = subprocess.run([*CLI, *args], cwd=tmp_path, stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=120)
    assert done.returncode == 2
    assert one_error_line(done.stderr, "table").endswith("cannot write to standard output: No space left on device")


def _close_stdout() -> None:  # in the child, before exec: `auvmj ... >&-`
    os.close(1)


@pytest.mark.parametrize("args", [["table"], ["table", "--json"], ["run", "--controller", "pd", "--duration", "1"]])
def test_a_closed_standard_output_is_one_line_and_exit_2(tmp_path, args):
    # Python starts with sys.stdout = None when descriptor 1 is closed (was AttributeError, exit 3)
    done = subprocess.run([*CLI, *args], cwd=tmp_path, stdout=None, stderr=subprocess.PIPE, text=True,
                          timeout=120, preexec_fn=_close_stdout)
    assert done.returncode == 2, done.stderr
    line = one_error_line(done.stderr, args[0])
    assert line.endswith("cannot write to standard output: it was closed when auvmj started")


def test_a_log_written_with_standard_output_closed_is_the_log_alone(tmp_path):
    # descriptor 1 is held on /dev/null: the log file does not take it and get what is printed there
    from auvmj.runlog.read import read_run_log

    done = subprocess.run([*CLI, "run", "--controller", "pd", "--duration", "1", "--log", "run.mcap"], cwd=tmp_path,
                          stdout=None, stderr=subprocess.PIPE, text=True, timeout=120, preexec_fn=_close_stdout)
    assert done.returncode == 2, done.stderr  # the table could not be printed
    log = read_run_log(tmp_path / "run.mcap")
    assert log.status == "complete" and log.time_ns[-1] == 1_000_000_000  # the whole 1 s


# --- library noise -----------------------------------------------------------------------------------

OVERFLOWING_LAW = """
import numpy as np
from controllers import PythonController

class Overflows(PythonController):
    def reset(self):
        pass
    def step(self, obs):
        return np.float64(1e308) * 10  # numpy: RuntimeWarning: overflow encountered in scalar multiply
"""

HUGE_MOMENT = """
mode = "realistic"
duration_s = 1.0
[disturbance]
constant_Nm = 1e300
"""


@pytest.mark.parametrize(("files", "args", "expected", "noise"), [
    # numpy's RuntimeWarning from a user's law, then auvmj's refusal of the inf it returned
    ({"law.py": OVERFLOWING_LAW}, ["--controller", "law.py:Overflows"], "returned inf: the command must be finite",
     "RuntimeWarning: overflow"),
    # MuJoCo's warning through dm_control's absl callback, then the physics' own verdict on it
    ({"s.toml": HUGE_MOMENT}, ["--controller", "pd", "--scenario", "s.toml"], "MuJoCo warning mjWARN_BADCTRL",
     "WARNING:absl:Nan, Inf or huge value in CTRL"),
])
def test_library_noise_stays_off_stderr_unless_debugging(tmp_path, files, args, expected, noise):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    env = {k: v for k, v in os.environ.items() if k != "AUVMJ_DEBUG"}
    done = run_cli("run", *args, "--duration", "1", cwd=tmp_path, env=env)
    assert done.returncode == 2, done.stderr
    assert expected in one_error_line(done.stderr, "run")
    debug = run_cli("run", *args, "--duration", "1", cwd=tmp_path, env={**env, "AUVMJ_DEBUG": "1"})
    assert debug.returncode == 2 and noise in debug.stderr  # the same run shows it: it was there to hide


# --- signals -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_signals_during_a_run_unwind_and_exit_128_plus_the_signal(tmp_path, signum, status):
    p = start_cli("run", "--controller", "pd", "--duration", "600", "--log", "run.mcap", cwd=tmp_path)
    wait_for(lambda: partial_files(tmp_path), "the run to open its log", p)
    os.kill(p.pid, signum)
    out, err = p.communicate(timeout=120)
    assert p.returncode == status, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("auvmj run: interrupted")
    assert list(tmp_path.iterdir()) == [], err  # the log's finally ran: no .partial, no log


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads the child's memory map from Linux /proc")
def test_ctrl_c_during_start_up_is_quiet(tmp_path):
    # SIGINT while the CLI is still importing its commands: sent once numpy's extension is mapped
    # into the child (its memory map, a state of the child rather than a guess about timing).
    p = start_cli("run", "--controller", "pd", "--duration", "600", cwd=tmp_path)
    wait_for(lambda: _has_mapped(p.pid, "numpy"), "the CLI to import numpy", p)
    os.kill(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and err.strip().endswith("interrupted")


def _has_mapped(pid: int, name: str) -> bool:
    try:
        with open(f"/proc/{pid}/maps") as maps:
            return name in maps.read()
    except OSError:
        return False


# --- output paths, checked before any work ---------------------------------------------------------


def _long_name(suffix: str) -> str:
    return "x" * 250 + suffix


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["run", "--controller", "pd", "--log", _long_name(".mcap")], "the file name is 255 bytes"),
        (["run", "--controller", "pd", "--log", "adir.mcap"], "is a directory"),
        (["run", "--controller", "pd", "--log", "afile/run.mcap"], "'afile' is a file, not a directory"),
        (["run", "--controller", "pd", "--log", "missing/run.mcap"], "the directory 'missing' does not exist"),
        (["run", "--controller", "pd", "--log", "/proc/run.mcap"], "cannot create files in '/proc'"),
        (["run", "--controller", "pd", "--log", "adir.mcap/"], "names a directory"),
        (["plot", "--out", "adir.png"], "is a directory"),
        (["plot", "--out", "afile/fig.png"], "is a file, not a directory"),
        (["plot", "--out", _long_name(".png")], "the file name is 254 bytes"),
        (["calibrate", "--out", "afile/m.xml"], "is a file, not a directory"),
        (["calibrate", "--out", "/proc/m.xml"], "cannot create files in '/proc'"),
        (["fidelity", "--log-dir", "afile"], "'afile' is a file, not a directory"),
        (["fidelity", "--log-dir", "/proc/logs"], "cannot create files in '/proc'"),
        (["fidelity", "--plot", "/proc/f.png"], "cannot create files in '/proc'"),
        (["fidelity", "--plot", "afile/f.png"], "is a file, not a directory"),
        # a missing directory is refused for every output, as for --log (it was made for --plot, --export)
        (["fidelity", "--plot", "missing/f.png"], "--plot 'missing/f.png': the directory 'missing' does not exist"),
        (["margins", "--plot", "missing/f.png"], "--plot 'missing/f.png': the directory 'missing' does not exist"),
        (["sweep", "--controller", "pd", "--plot", "missing/f.png"], "--plot 'missing/f.png': the directory 'missing' does not exist"),
        (["plot", "--out", "missing/f.png"], "--out 'missing/f.png': the directory 'missing' does not exist"),
        (["tune", "--on", "ideal", "--export", "missing/t.json"],
         "--export 'missing/t.json': the directory 'missing' does not exist"),
        (["campaign", str(SPEC), "--out", "afile"], "--out 'afile': 'afile' is a file, not a directory"),
        (["campaign", str(SPEC), "--out", "afile/c"], "--out 'afile/c': 'afile' is a file, not a directory"),
        (["campaign", str(SPEC), "--out", "/proc/c"], "--out '/proc/c': cannot create files in '/proc'"),
    ],
)
def test_unusable_output_paths_are_refused_before_any_work(tmp_path, monkeypatch, capsys, args, expected):
    if "/proc/" in " ".join(args) and not os.path.isdir("/proc/self"):
        pytest.skip("needs Linux /proc")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir.mcap").mkdir()
    (tmp_path / "adir.png").mkdir()
    (tmp_path / "afile").write_text("x")
    before = sorted(tmp_path.rglob("*"))
    assert cli.main(args) == 2
    assert expected in one_error_line(capsys.readouterr().err, args[0])  # one line: no "[1/10]" progress first
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize(
    ("args", "name"),
    [(["fidelity", "--controller", "pd", "--plot", "mine.png"], "mine.png"),
     (["margins", "--controller", "pd", "--plot", "mine.png"], "mine.png"),
     (["sweep", "--controller", "pd", "--plot", "mine.png"], "mine.png"),
     (["plot", "--out", "mine.png"], "mine.png"),
     (["tune", "--on", "ideal", "--export", "mine.json"], "mine.json"),
     (["calibrate", "--out", "m.xml"], "m.failed-check.xml")],
)
def test_an_existing_output_is_refused_without_overwrite_for_every_output(tmp_path, monkeypatch, capsys, args, name):
    # one policy, --log's and --out's: --plot and --export replaced files silently, calibrate its failed-check file
    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_text("a user's file")
    assert cli.main(args) == 2
    line = one_error_line(capsys.readouterr().err, args[0])
    assert f"{name!r} exists; use --overwrite to replace it" in line
    assert (tmp_path / name).read_text() == "a user's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_overwrite_replaces_a_plot(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fig.png").write_text("old")
    assert cli.main(["plot", "--out", "fig.png", "--overwrite"]) == 0
    assert (tmp_path / "fig.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize(
    "args",
    [["run", "--controller", "pd", "--duration", "0.1", "--log", "ro/run.mcap"], ["plot", "--out", "ro/fig.png"],
     ["calibrate", "--out", "ro/m.xml"], ["fidelity", "--log-dir", "ro/logs"]],
)
def test_a_read_only_file_system_is_refused_before_any_work(tmp_path, read_only_dir, monkeypatch, capsys, args):
    monkeypatch.chdir(tmp_path)
    assert cli.main(args) == 2
    assert "Read-only file system" in one_error_line(capsys.readouterr().err, args[0])


@pytest.mark.parametrize(
    ("args", "name"),
    [(["run", "--controller", "pd", "--duration", "5", "--log", "small/run.mcap"], "run.mcap"),
     (["plot", "--out", "small/fig.png"], "fig.png")],
)
def test_a_full_disk_is_one_line_naming_the_path_and_the_cause(tmp_path, full_disk, args, name):
    done = run_cli(*args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    line = one_error_line(done.stderr, args[0])  # one line: none of the SDK's per-message warnings
    assert f"'small/{name}': No space left on device" in line
    assert list(full_disk.iterdir()) == []  # nothing half-written, no temporary file


def test_the_logs_directory_deleted_during_the_run(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    p = start_cli("run", "--controller", "pd", "--duration", "25", "--log", "logs/run.mcap", cwd=tmp_path)
    wait_for(lambda: partial_files(logs), "the run to open its log", p)
    for f in logs.iterdir():
        f.unlink()
    logs.rmdir()
    _, err = p.communicate(timeout=300)
    assert p.returncode == 2
    assert one_error_line(err, "run").endswith("cannot write the log 'logs/run.mcap': its directory 'logs' no longer exists")
