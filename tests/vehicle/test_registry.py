"""The vehicle a scenario names (auvmj.vehicle.registry, auvmj.sim.setup): REMUS 100 in the loop, depth
keeping on it, and the paper's vehicle exactly as before the key existed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import one_error_line, run_cli

from auvmj import scenario as S
from auvmj.errors import InputError
from auvmj.linear.closed_loop import loop_stability
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import build_model, episode_config

# A pitch controller designed on REMUS 100's own linear model (a lead, C(s) = -3 (s + 1) / (0.05 s + 1)):
# stable on it, unlike the paper's gains.
REMUS_LEAD = '[controller]\nid = "tf"\nnum = [-3.0, -3.0]\nden = [0.05, 1.0]\n'


@pytest.fixture(scope="module")
def remus():
    return build_model(S.loads('vehicle = "remus100"'))


def test_the_paper_vehicle_is_the_default_and_its_scenario_text_is_unchanged():
    text = S.DEFAULT_SCENARIO.to_toml()
    assert S.DEFAULT_SCENARIO.vehicle == "paper"
    assert "vehicle" not in text and "depth_loop" not in text and "quantity" not in text


def test_a_vehicle_of_its_own_flies_in_realistic_mode_and_has_no_plant():
    s = S.loads('vehicle = "remus100"')
    assert s.mode == "realistic" and "[plant]" not in s.to_toml()
    assert S.loads(s.to_toml()) == s
    with pytest.raises(InputError, match=r"\[plant\] is what the paper's vehicle is calibrated to"):
        S.loads('vehicle = "remus100"\n[plant]\nb = -2.0\n')
    with pytest.raises(InputError, match="cruise_speed_m_s = 2.0: the paper's vehicle"):
        S.loads("cruise_speed_m_s = 2.0")
    with pytest.raises(InputError, match="vehicle = 'boat': must be 'paper' or 'remus100', or the path"):
        S.loads('vehicle = "boat"')
    with pytest.raises(InputError, match="no such vehicle file"):
        S.loads('vehicle = "missing.xml"')


def test_a_depth_reference_reads_back_and_refuses_what_is_not_a_depth(tmp_path):
    s = S.loads('vehicle = "remus100"\n[reference]\nquantity = "depth"\nkind = "steps"\ntimes_s = [0.0, 30.0]\n'
                'values_m = [5.0, 2.0]\n')
    assert s.reference.is_depth and not s.reference.is_step and s.reference.values_m == (5.0, 2.0)
    assert S.loads(s.to_toml()) == s
    with pytest.raises(InputError, match="reference.amplitude_deg = 1.0: not a key of a 'step' reference"):
        S.loads('[reference]\nquantity = "depth"\namplitude_deg = 1.0\n')
    with pytest.raises(InputError, match=r"reference.amplitude_m = 500.0: must be within \+-100 m"):
        S.loads('[reference]\nquantity = "depth"\namplitude_m = 500.0\n')
    csv = tmp_path / "dive.csv"
    csv.write_text("t_s,depth_m\n0,0\n10,3\n")
    f = S.loads(f'[reference]\nquantity = "depth"\nkind = "file"\npath = "{csv}"\n')
    assert f.reference.file_values_m == (0.0, 3.0)


def test_remus_has_its_own_linear_model_on_which_the_papers_gains_are_unstable(remus):
    import controllers

    # open loop: the Munk moment makes the vertical-plane vehicle unstable (physics-facts: poles with
    # positive real part for REMUS 100 at 1.5 m/s with heave coupled)
    assert max(p.real for p in remus.plant.poles) > 0.0
    for cid in ("pd_i", "i_pd", "i_1st", "i_2nd"):
        assert not loop_stability(remus.plant, controllers.make(cid)).stable, cid
    lead = controllers.make("tf", num=[-3.0, -3.0], den=[0.05, 1.0])
    assert loop_stability(remus.plant, lead).stable
    # the loop commands the plane about its trim angle, inside both stops
    assert 0.0 < remus.deflection_limit_rad < remus.vehicle.servo.deflection_limit_rad


def test_the_papers_gains_on_remus_are_refused_unless_asked_for(tmp_path):
    result = run_cli("run", "--vehicle", "remus100", "--controller", "i_pd", "--duration", "1", cwd=tmp_path)
    assert result.returncode == 2
    line = one_error_line(result.stderr, "run")
    assert "unstable closed loop" in line and "--allow-unstable runs it anyway" in line


def test_depth_keeping_dives_nose_down_and_settles_on_the_depth(remus):
    s = S.loads('vehicle = "remus100"\nduration_s = 60.0\n' + REMUS_LEAD
                + '[reference]\nquantity = "depth"\namplitude_m = 5.0\n')
    episode = run_episode(episode_config(s), model=remus)
    m, o = episode.metrics, episode.observed
    assert m is not None and m.settled and abs(m.steady_state_error) < 0.02
    assert m.overshoot_pct < 5.0
    assert o["depth"][-1] == pytest.approx(5.0, abs=0.1)
    dive = o["theta"][o["t"] < 10.0]
    assert dive.min() < -math.radians(5.0)  # nose down to go deeper
    assert np.all(np.abs(o["theta_ref"]) <= math.radians(15.0) + 1e-12)  # the outer loop's pitch limit
    assert np.all(np.isfinite(o["speed"])) and abs(o["speed"][0] - 1.5) < 0.01


def test_a_depth_reference_needs_a_vehicle_free_in_heave():
    with pytest.raises(InputError, match="pitches on a hinge"):
        run_episode(episode_config(S.loads('[reference]\nquantity = "depth"\namplitude_m = 1.0\n'
                                           '[controller]\nid = "pd"\n')))


def test_the_orbital_velocity_is_the_surface_motion_where_it_is_computed():
    """At the surface of a sea met at rest (d = 0, U = 0), the vertical orbital velocity is d(eta)/dt, and
    the horizontal one has the elevation's amplitude spectrum x w: checked against wave_elevation."""
    from auvmj.sim.disturbance import orbital_velocity_sequence, wave_elevation

    spec = S.DisturbanceSpec(waves_significant_height_m=1.0, waves_peak_period_s=8.0, waves_depth_m=0.0,
                             waves_heading_deg=180.0)
    dt, steps = 0.01, 2000
    flow = orbital_velocity_sequence(spec, 3, steps=steps, dt=dt, forward_speed_m_s=0.0, gravity_m_s2=9.81)
    t = np.arange(steps) * dt
    eta = wave_elevation(spec, 3, t, forward_speed_m_s=0.0, gravity_m_s2=9.81)
    assert flow[1:-1, 2] == pytest.approx(np.gradient(eta, dt)[1:-1], abs=2e-3)
    assert np.all(flow[:, 1] == 0.0) and np.std(flow[:, 0]) > 0.1


def test_waves_reach_remus_through_the_flow(remus):
    base = 'vehicle = "remus100"\nduration_s = 8.0\n' + REMUS_LEAD + '[reference]\nkind = "steps"\ntimes_s = [0.0]\nvalues_deg = [0.0]\n'
    calm = run_episode(episode_config(S.loads(base)), model=remus)
    waves = S.loads(base + "[disturbance]\nwaves_significant_height_m = 1.0\nwaves_peak_period_s = 8.0\n")
    from auvmj.sim.setup import conditions

    config = episode_config(waves)
    c = conditions(config, remus)
    frame = c["water_frame"]  # flown in the frame that moves with the water (auvmj.sim.disturbance.water_frame)
    assert frame.acceleration.shape == (8000, 3) and np.max(np.abs(frame.acceleration)) > 0.05
    assert np.max(np.abs(frame.displacement)) > 0.05
    assert c["disturbance"] is None or not np.any(c["disturbance"])  # no pendulum moment on this vehicle
    rough = run_episode(config, model=remus)
    assert np.max(np.abs(calm.signals["theta"])) < 1e-6
    assert np.max(np.abs(rough.signals["theta"])) > math.radians(0.05)


REPO = Path(__file__).resolve().parents[2]


def test_the_docs_lead_on_remus_runs_as_written(tmp_path):
    """docs/remus100.md: the lead designed on REMUS 100, a 1 deg step for 20 s."""
    import json

    result = run_cli("run", "--vehicle", "remus100", "--controller", str(REPO / "examples" / "remus100_controllers.py")
                     + ":Lead", "--duration", "20", "--json", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    m = json.loads(result.stdout)["metrics"]
    assert m["overshoot_pct"] == pytest.approx(0.0, abs=0.05)
    assert m["settling_time_s"] == pytest.approx(9.5, abs=0.1)  # the page: 9.5 s
    assert m["steady_state_error"] == pytest.approx(-0.004, abs=0.0005)


def test_the_docs_speed_campaign_at_one_speed(remus):
    """docs/remus100.md's campaign, reduced: its file as the campaign reads it, and the lead at 1.5 m/s (the
    model built once) settling as the page's table says (6.0 s)."""
    from auvmj.campaign import spec

    c = spec.load(REPO / "campaigns" / "remus100_speed.toml")
    assert c.grid_points == 4 and len(c.controllers) == 3
    draw = next(c.draw(e) for e in range(c.grid_points * len(c.controllers))
                if c.draw(e).values["cruise_speed_m_s"] == 1.5 and c.draw(e).controller.endswith(":Lead"))
    episode = run_episode(episode_config(c.scenario(draw)), model=remus)
    assert episode.metrics.settling_time_s == pytest.approx(6.0, abs=0.05)


def test_the_shipped_depth_scenarios_run_as_the_page_says(remus):
    figures = {}
    for name in ("remus100_hold_5m", "remus100_depth_change", "remus100_depth_change_waves"):
        s = S.load(REPO / "scenarios" / f"{name}.toml")
        figures[name] = run_episode(episode_config(s), model=remus)
    hold = figures["remus100_hold_5m"].depth_figures
    assert hold["depth_max_abs_error_m"] < 1e-3
    change = figures["remus100_depth_change"].metrics
    assert change.overshoot_pct == pytest.approx(0.0, abs=0.05) and change.settling_time_s == pytest.approx(38, abs=0.5)
    waves = figures["remus100_depth_change_waves"]
    assert waves.metrics.overshoot_pct == pytest.approx(7.4, abs=0.1)  # the page: 7.4 %, 1.20 m/s through the water
    assert waves.depth_figures["lowest_speed_m_s"] == pytest.approx(1.205, abs=0.005)
