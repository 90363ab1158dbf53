"""Campaigns on a real local Ray cluster (127.0.0.1 only), one for the module: the same rows as in process."""

import os

import pytest

ray = pytest.importorskip("ray")

from auvmj.campaign import spec  # noqa: E402
from auvmj.campaign.execute import RayBackend, batch_rows, run_campaign  # noqa: E402
from auvmj.campaign.results import ResultsDir, table  # noqa: E402

SPEC = """
[campaign]
name = "ray"
controllers = ["pd_i", "i_2nd"]
samples = 4
seed = 3
batch_size = 3
[base]
mode = "realistic"
duration_s = 2.0
transient_s = 1.0
[axes]
"servo.lag_s" = { uniform = [0.02, 0.2] }
"sensors.pitch_noise_deg" = { choice = [0.0, 0.05] }
"""


@pytest.fixture(scope="module")  # one cluster for all Ray tests, stopped before the rest of the suite
def cluster():
    # keep the node, GCS and workers on loopback (physics-facts.md, Ray)
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def test_ray_gives_the_same_rows_as_in_process(tmp_path, cluster):
    c = spec.loads(SPEC)
    expected = table(c, [r for b in c.batches() for r in batch_rows(c, b)]).to_pylist()
    out = tmp_path / "ray"
    run_campaign(c, out, RayBackend("auto"), progress=False)
    assert ResultsDir(out).read(c).to_pylist() == expected
    assert len(list((out / "results").glob("part-*.parquet"))) == len(c.batches()) == 3


def _ray_task_workers():
    """Ray worker processes running a campaign batch now (Ray titles them ray::<function>)."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if open(f"/proc/{d}/cmdline", "rb").read().startswith(b"ray::_worker_batch"):
                    found.append(int(d))
            except OSError:
                pass
    return found


def test_a_killed_ray_worker_has_its_batch_retried(tmp_path, cluster):
    import signal
    import threading
    import time

    c = spec.loads(SPEC.replace("samples = 4", "samples = 12").replace("batch_size = 3", "batch_size = 2"))
    killed = []

    def kill_one():
        deadline = time.monotonic() + 300
        while not killed and time.monotonic() < deadline:
            for pid in _ray_task_workers():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                break
            time.sleep(0.01)

    killer = threading.Thread(target=kill_one)
    killer.start()
    out = tmp_path / "killed"
    try:
        run_campaign(c, out, RayBackend("auto"), progress=False)
    finally:
        killer.join()
    assert killed, "no Ray worker was seen running a batch"
    rows = ResultsDir(out).read(c).to_pylist()
    assert [r["episode"] for r in rows] == list(range(c.episodes))  # every episode exactly once
    assert rows == table(c, [r for b in c.batches() for r in batch_rows(c, b)]).to_pylist()
