"""Shared fixtures: the paper's plant calibrated in each mode (built once), the real CLI in a
subprocess, and file systems that fail the way disks do."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

# Before anything loads numpy's or SciPy's OpenBLAS (it reads the variable once, when loaded): one BLAS
# thread per process. The suite runs in two xdist workers on two cores already, and its matrices are
# tiny (a 5x5 expm per tuner evaluation), so BLAS threads only spin: measured on the 2-core machine
# under load, expm of a 5x5 matrix cost 5.6 ms of CPU with OpenBLAS's default threads and 0.064 ms with
# one, and tests/linear/test_tuning.py 22.5 s of CPU against 10.7 s. The CLI's subprocesses, the
# campaign's worker processes and Ray's workers inherit it. A value already set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Bytecode written once and reused: this machine's environment sets PYTHONDONTWRITEBYTECODE=1, so each of the
# suite's ~100 CLI subprocesses compiled auvmj's modules anew (measured: `auvmj table` 0.9 s with it, 0.8 s
# without, warm). __pycache__/ is git-ignored.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

# First, before anything imports mujoco: auvmj.gym gives MuJoCo's renderer a headless OpenGL backend
# (MUJOCO_GL is read once, at mujoco's import); tests/test_gym.py renders frames in this process.
import auvmj.gym  # noqa: F401, I001
from auvmj.vehicle.calibration import build_model

CLI = [sys.executable, "-m", "auvmj"]


@pytest.fixture(scope="session")
def ideal():
    return build_model(mode="ideal")


@pytest.fixture(scope="session")
def realistic():
    return build_model(mode="realistic")


def run_cli(*args: str, cwd: Path, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """``python -m auvmj ARGS`` in ``cwd``, text output captured."""
    return subprocess.run([*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, **kwargs)


def start_cli(*args: str, cwd: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)


def wait_for(predicate, what: str, process: subprocess.Popen | None = None, limit_s: float = 120.0) -> None:
    """Poll ``predicate`` until true (a state of the child, not a timing assumption)."""
    deadline = time.monotonic() + limit_s
    while not predicate():
        if process is not None and process.poll() is not None:
            raise AssertionError(f"the process ended before {what}: {process.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.02)


def partial_files(directory: Path) -> list[Path]:
    return sorted(directory.glob(".*.partial"))


def one_error_line(stderr: str, command: str) -> str:
    """The stderr of a refused command: exactly one error line, ``auvmj COMMAND: error: ...``, no
    traceback (the command's own one-line warnings before it aside)."""
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith(f"auvmj {command}: warning: ")]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"auvmj {command}: error: "), stderr
    return lines[0]


def _tmpfs(tmp_path: Path, name: str, options: str):
    """A directory with a tmpfs of ``options`` mounted on it, unmounted afterwards; skipped where
    mounting needs root that the tests do not have."""
    if os.name != "posix" or (hasattr(os, "geteuid") and os.geteuid() != 0):
        pytest.skip("mounting a tmpfs needs root")
    d = tmp_path / name
    d.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(d)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip() or 'mount failed'}")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.fixture
def full_disk(tmp_path):
    """A directory on a 64 KiB tmpfs: room for the temporary files, not for a log, a plot or a model."""
    yield from _tmpfs(tmp_path, "small", "size=64k")


@pytest.fixture
def read_only_dir(tmp_path):
    """A read-only file system (EROFS): refused even for root, unlike a chmod'ed directory."""
    yield from _tmpfs(tmp_path, "ro", "ro,size=64k")
