"""auvmj.sim.setup: an episode config is a controller and its scenario; the step is held as given."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.errors import InputError
from auvmj.runlog.read import read_run_log
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import EpisodeConfig, episode_config, is_paper_question, step_config, step_scenario
from controllers import make

# Steps in rad whose round trip through degrees is not themselves (about 1 value in 20): held exactly.
ROUND_TRIP_MISSES = [x for x in np.linspace(1e-3, 0.045, 2001).tolist() if math.radians(math.degrees(x)) != x]


def test_the_sample_has_round_trip_misses():
    assert len(ROUND_TRIP_MISSES) > 20  # the case the exact field is for (no vacuous test below)


def test_a_step_in_rad_is_held_exactly_and_one_in_degrees_converted_once():
    for x in ROUND_TRIP_MISSES:
        assert step_config(make("pd"), x).amplitude_rad == x
    for deg in (0.7, 2.3, 3.0, 3.7, 5.0):  # TOML and --amplitude-deg: radians(deg), as the run always took it
        s = S.loads(f"[controller]\nid = \"pd\"\n[reference]\namplitude_deg = {deg!r}\n")
        assert episode_config(s).amplitude_rad == math.radians(deg)
        assert s.reference.amplitude_rad is None and s.reference.keys()["amplitude_deg"] == deg  # written as given


def test_the_config_reads_the_scenario_and_nothing_else():
    c = step_config(make("i_pd"), 0.03, duration_s=4.0, step_time_s=0.5, mode="realistic", control_rate_hz=50.0,
                    anti_windup=False, allow_unstable=True)
    assert dataclasses.fields(c) == dataclasses.fields(EpisodeConfig)
    assert [f.name for f in dataclasses.fields(c)] == ["controller", "scenario", "allow_unstable"]
    assert (c.amplitude_rad, c.step_time_s, c.duration_s, c.mode, c.control_rate_hz, c.anti_windup) == (
        0.03, 0.5, 4.0, "realistic", 50.0, False)
    assert c.allow_unstable and c.transient_s == S.DEFAULT_SCENARIO.transient_s
    assert c.scenario == step_scenario(0.03, duration_s=4.0, step_time_s=0.5, mode="realistic", control_rate_hz=50.0,
                                       anti_windup=False)
    faster = dataclasses.replace(c, scenario=dataclasses.replace(c.scenario, control_rate_hz=200.0))
    assert faster.control_rate_hz == 200.0 and faster.amplitude_rad == 0.03


def test_the_old_positional_step_is_refused_naming_step_config():
    with pytest.raises(TypeError, match="step_config"):
        EpisodeConfig(make("pd"), math.radians(1.0))
    with pytest.raises(InputError, match="mode must be one of"):
        step_config(make("pd"), 0.01, mode="fast")


def test_a_step_is_given_in_one_unit():
    with pytest.raises(ValueError, match="not both"):
        S.ReferenceSpec(kind="step", amplitude_deg=1.0, amplitude_rad=0.01)
    with pytest.raises(ValueError, match="not both"):
        S.ReferenceSpec(kind="sine", amplitude_deg=None, amplitude_rad=0.01, period_s=5.0)
    q = step_scenario(ROUND_TRIP_MISSES[0])
    moved = S.with_overrides(q, step_time_s=1.0)  # a flag on a step in rad keeps it in rad, exactly
    assert moved.reference.amplitude_rad == ROUND_TRIP_MISSES[0] and moved.reference.time_s == 1.0
    again = S.with_overrides(q, amplitude_deg=2.0)  # the flag gives degrees: the step is then in degrees
    assert again.reference.amplitude_deg == 2.0 and again.reference.amplitude_rad is None
    # TOML holds degrees: a step in rad is written as its nearest degrees, and reads back in degrees
    written = q.to_dict()["reference"]
    assert written == {"kind": "step", "amplitude_deg": math.degrees(ROUND_TRIP_MISSES[0]), "time_s": 0.0}
    assert S.loads(q.to_toml()).reference.step_rad == math.radians(math.degrees(ROUND_TRIP_MISSES[0]))


def test_only_the_step_config_question_is_the_papers_question():
    q = step_config(make("pd"), 0.02, duration_s=3.0, mode="realistic", control_rate_hz=50.0).scenario
    assert is_paper_question(q)
    assert is_paper_question(dataclasses.replace(q, mode="ideal", control_rate_hz=None))  # fidelity's attribution
    noisy = dataclasses.replace(q, sensors=S.SensorSpec(pitch_noise_deg=0.1))
    assert not is_paper_question(noisy)
    assert not is_paper_question(S.with_overrides(S.DEFAULT_SCENARIO, amplitude_deg=1.0))  # described: in degrees
    assert not is_paper_question(S.DEFAULT_SCENARIO)


def test_a_step_config_log_records_the_step_in_rad_exactly_and_no_scenario(tmp_path):
    x = ROUND_TRIP_MISSES[len(ROUND_TRIP_MISSES) // 2]
    run_episode(step_config(make("pd"), x, duration_s=0.2, mode="realistic"), log_path=tmp_path / "q.mcap")
    meta = read_run_log(tmp_path / "q.mcap").metadata
    assert meta["auvmj.run"]["amplitude_rad"] == repr(x) and "auvmj.scenario" not in meta
    s = S.loads(f"mode = \"realistic\"\nduration_s = 0.2\n[controller]\nid = \"pd\"\n[reference]\n"
                f"amplitude_deg = {math.degrees(x)!r}\n")
    run_episode(episode_config(s), log_path=tmp_path / "s.mcap")
    meta = read_run_log(tmp_path / "s.mcap").metadata
    assert meta["auvmj.run"]["amplitude_rad"] == repr(math.radians(math.degrees(x))) and "auvmj.scenario" in meta
