"""fidelity and sweep on either engine: the batched one (default) and the dm_control loop print the same."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auvmj.cli import main
from auvmj.runlog.read import read_run_log
from auvmj.sim.engines import run_episodes
from auvmj.sim.setup import step_config
from controllers import make

REL = 1e-6


def _close(a, b, path=""):
    """Equal JSON trees, floats to 1e-6 relative (paths are compared by name only)."""
    if isinstance(b, dict):
        assert a.keys() == b.keys(), path
        for k in b:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(b, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(b, float):
        assert a == pytest.approx(b, rel=REL, abs=1e-12), path
    elif isinstance(b, str) and b.endswith(".mcap"):
        assert Path(a).name == Path(b).name, path
    else:
        assert a == b, path


def _run_json(capsys, argv):
    code = main(argv)
    out = json.loads(capsys.readouterr().out)
    return code, out


def test_fidelity_prints_the_same_figures_and_logs_on_both_engines(tmp_path, capsys):
    common = ["fidelity", "--controller", "pd_i", "--controller", "i_1st", "--duration", "6", "--json"]
    code_b, batch = _run_json(capsys, common + ["--log-dir", str(tmp_path / "b"), "--threads", "2"])
    code_l, loop = _run_json(capsys, common + ["--log-dir", str(tmp_path / "l"), "--engine", "loop"])
    assert code_b == code_l == 0
    _close(batch, loop)
    names = sorted(p.name for p in (tmp_path / "l").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir()) and len(names) == 4
    for name in names:
        a, b = read_run_log(tmp_path / "b" / name), read_run_log(tmp_path / "l" / name)
        assert np.array_equal(a.time_ns, b.time_ns)
        for field in ("theta", "theta_ref", "q", "delta_cmd", "delta", "error"):
            assert np.max(np.abs(a.signal(field) - b.signal(field))) <= 1e-9, (name, field)
        assert a.metadata == b.metadata
        numbers = {k for k, v in b.metrics.items() if isinstance(v, float)}  # reason is text or None
        assert a.metrics.keys() == b.metrics.keys()
        assert {k: a.metrics[k] for k in numbers} == pytest.approx({k: b.metrics[k] for k in numbers}, rel=1e-9)
        assert all(a.metrics[k] == b.metrics[k] for k in b.metrics if k not in numbers)


def test_sweep_prints_the_same_figures_on_both_engines(capsys):
    common = ["sweep", "--controller", "i_1st", "--amplitudes-deg", "1", "3.5", "--duration", "6", "--json"]
    _, batch = _run_json(capsys, common)
    _, loop = _run_json(capsys, common + ["--engine", "loop"])
    _close(batch, loop)
    assert [r["saturated"] for r in batch["rows"]] == [False, True]


@pytest.mark.parametrize("argv, message", [
    (["sweep", "--controller", "pd", "--threads", "0"], "--threads must be a positive whole number, got 0"),
    (["fidelity", "--threads", "-1", "--no-logs"], "--threads must be a positive whole number, got -1"),
    (["fidelity", "--controller", "nope", "--no-logs"], "unknown controller id 'nope'"),
])
def test_bad_engine_input_is_one_line_and_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_unknown_engine_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--controller", "pd", "--engine", "gpu"])
    assert exit_.value.code == 2
    assert "invalid choice: 'gpu'" in capsys.readouterr().err


def test_interrupting_a_batch_leaves_no_log(tmp_path, ideal):
    """Ctrl-C arrives while the batch runs (here from its progress callback, which runs between
    control periods like any Python code the interrupt lands in): no log is written at all."""
    configs = [step_config(make(cid), math.radians(1.0), duration_s=2.0) for cid in ("pd", "i_2nd")]

    def interrupt(fraction):
        if fraction >= 0.5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_episodes(configs, models=[ideal, ideal], log_paths=[tmp_path / "a.mcap", tmp_path / "b.mcap"],
                     progress=interrupt)
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_mid_batch_exits_130_with_nothing_half_written(tmp_path):
    logs = tmp_path / "logs"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    # SIGINT back to its default in the child (a test run in the background inherits it ignored, and
    # Python then installs no KeyboardInterrupt handler).
    proc = subprocess.Popen([sys.executable, "-m", "auvmj", "fidelity", "--log-dir", str(logs)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # The log directory appears once the command runs (after the imports, which take tens of
        # seconds on a loaded machine), just before the models are built and the batch runs.
        deadline = time.monotonic() + 300.0
        while not logs.exists() and proc.poll() is None:
            if time.monotonic() > deadline:
                pytest.fail("auvmj fidelity did not start within 300 s")
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt arrived")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    for path in logs.iterdir():  # only complete logs, never a partial or temporary file
        assert path.suffix == ".mcap" and ".incomplete" not in path.name and not path.name.startswith(".")
        assert read_run_log(path).status == "complete"


def test_waves_through_the_flow_are_refused_by_the_batch_and_routed_to_the_loop():
    """REMUS 100 in a sea state flies in the water's frame (opt.gravity = g - a per physics step): batch.loop_only
    names it, run_batch refuses it in one line and run_episodes runs it in the loop, the loop's bits."""
    import dataclasses

    from auvmj import scenario as S
    from auvmj.errors import InputError
    from auvmj.sim.batch import loop_only, run_batch
    from auvmj.sim.episode import run_episode
    from auvmj.sim.setup import build_model, episode_config

    s = S.loads('vehicle = "remus100"\nduration_s = 0.5\ntransient_s = 0.1\n[controller]\n'
                'id = "examples/remus100_controllers.py:Lead"\n[reference]\nkind = "steps"\ntimes_s = [0.0]\n'
                'values_deg = [1.0]\n[disturbance]\nwaves_significant_height_m = 1.0\nwaves_peak_period_s = 8.0\n',
                base_dir=Path(__file__).resolve().parents[2])
    config, model = episode_config(s), build_model(s)
    assert loop_only(config, model) == "waves through the flow (vehicle 'remus100' in a sea state)"
    assert loop_only(episode_config(dataclasses.replace(s, disturbance=S.DisturbanceSpec())), model) is None
    with pytest.raises(InputError, match=r"^episode 0: the batched engine does not run waves through the flow .*'loop'$"):
        run_batch([config], models=model)
    (routed,) = run_episodes([config], models=[model])
    assert np.array_equal(routed.signals["theta"], run_episode(config, model=model).signals["theta"])
