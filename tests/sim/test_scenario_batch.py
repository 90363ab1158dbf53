"""The batched engine takes scenarios: for each, the same trajectory, measurements and figures as the
dm_control loop (issue 9; the engine's own equality is in tests/test_batch.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.sim.batch import run_batch
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import episode_config, step_config
from controllers import make

SCENARIOS = [
    ('mode = "ideal"\nduration_s = 3.0\nseed = 1\n[controller]\nid = "i_1st"\n[sensors]\npitch_noise_deg = 0.1\n'
     "pitch_bias_deg = 0.05\nrate_noise_deg_s = 0.3\nquantization_deg = 0.02\ndelay_steps = 3\n"
     "[disturbance]\nsine_Nm = 0.1\nsine_period_s = 1.5\n"),
    ('mode = "realistic"\nduration_s = 3.0\nseed = 2\n[controller]\nid = "pd_i"\n[initial]\npitch_deg = 1.5\n'
     'rate_deg_s = -2.0\n[reference]\nkind = "ramp"\nrate_deg_s = 1.0\nhold_deg = 1.0\n[disturbance]\n'
     "random_rms_Nm = 0.05\nwaves_significant_height_m = 1.0\nwaves_peak_period_s = 6.0\n"),
    ('mode = "realistic"\nduration_s = 3.0\n[controller]\nid = "i_2nd"\n[reference]\namplitude_deg = 1.0\n'
     "time_s = 0.5\n[plant]\na0 = 17.7\n[servo]\nlag_s = 0.1\nrate_deg_s = 40.0\n"),
    ('mode = "realistic"\nduration_s = 3.0\nseed = 5\n[controller]\nid = "i_pd"\n[reference]\nkind = "steps"\n'
     "times_s = [0.0, 1.5]\nvalues_deg = [0.5, -0.5]\n[sensors]\nrate_noise_deg_s = 1.0\ndelay_steps = 1\n"),
]


def test_a_batch_of_scenarios_equals_each_run_in_the_loop():
    configs = [episode_config(S.loads(text)) for text in SCENARIOS]
    configs.append(step_config(make("pd"), math.radians(1.0), duration_s=3.0))  # the paper's question, in the mix
    batch = run_batch(configs, threads=2)
    for i, config in enumerate(configs):
        loop, b = run_episode(config), batch.episode(i)
        assert np.max(np.abs(loop.signals["theta"] - b.signals["theta"])) <= 1e-9, i
        if not config.paper_question:  # the paper's question keeps the recorder's signals only
            assert np.array_equal(loop.signals["theta_ref"], b.signals["theta_ref"]), i
            assert np.array_equal(loop.signals["disturbance"], b.signals["disturbance"]), i
            for name in ("theta_measured", "q_measured"):
                assert np.max(np.abs(loop.observed[name] - b.observed[name])) <= 1e-9, (i, name)
        assert (loop.metrics is None) == (b.metrics is None)
        a_m, b_m = loop.metrics_dict(), b.metrics_dict()
        assert a_m.keys() == b_m.keys()
        for key, value in a_m.items():
            if isinstance(value, float):
                assert b_m[key] == pytest.approx(value, rel=1e-6, abs=1e-12), (i, key)
            else:
                assert b_m[key] == value, (i, key)


def test_run_all_controllers_under_one_scenario(capsys):
    import json

    from auvmj.cli import main

    path = str(Path(__file__).resolve().parents[2] / "scenarios" / "noisy_ahrs.toml")
    args = ["run", "--scenario", path, "--duration", "3", "--json"]
    assert main([*args, "--controller", "all"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["controller"] for r in rows] == ["pd_i", "i_pd", "i_1st", "i_2nd", "pd"]
    assert main([*args, "--controller", "i_2nd"]) == 0
    alone = json.loads(capsys.readouterr().out)["metrics"]
    for key, value in alone.items():
        if isinstance(value, float):
            assert rows[3]["metrics"][key] == pytest.approx(value, rel=1e-6, abs=1e-12), key
    assert main(["run", "--controller", "all", "--log", "x.mcap"]) == 2
    assert "not several or all" in capsys.readouterr().err
