"""REMUS 100 in waves, the testbed's own run against the numpy reference with the flow's acceleration.

The testbed flies a vehicle whose waves act through the flow in the frame that moves with the water
(``auvmj.sim.disturbance.water_frame``: opt.wind = 0, opt.gravity = g - a every physics step, a the acceleration of
the flow met along the vehicle's path), so MuJoCo's weight, ``gravcomp`` buoyancy and joint armature carry the
Froude-Krylov force rho V a and the added mass's reaction to the accelerating water, M_A (a + q (-w_c, u_c)), which
its fluid model (velocity terms only) has not; what the loop sees is in the earth frame (depth: the model's plus the
water's displacement). The shipped wave scenario (``scenarios/remus100_depth_change_waves.toml``: Hs 1 m, Tp 8 s,
Pierson-Moskowitz, head seas, 5 m, seed 0, the 5 m depth change under its lead and depth loop) is run for its first
20 s through ``run_episode``; the reference (``prestero.simulate``, realised terms, the same controllers stepped on
its own state) flies it with the flow's velocity and acceleration (``prestero.flow_forces``), or the velocity only.

Measured (the model card's table, ``STATED``): against the reference with the along-path acceleration, pitch 0.047 deg
RMS (0.16 peak), depth 0.006 m RMS (0.008 peak): the testbed is that reference. Against the reference with the local
acceleration (d/dt at a fixed point, the wave frequency; ``orbital_acceleration_sequence``) 0.72 deg RMS (1.8 peak),
0.036 m RMS (0.055 peak): the Doppler part, kU/w = 0.12 at the peak frequency, a ninth of the 6.6 deg RMS (21.8 peak)
that leaving the acceleration out cost: the testbed's former treatment (the orbital velocity as opt.wind each physics
step, flown by hand here) against the same reference; that treatment is the velocity-only reference to 0.10 deg RMS
(0.25 peak), 0.005 m, so what it missed is the acceleration. The waves' own effect (waves minus still water) in the
testbed: pitch 3.55 deg RMS (11.5 peak), depth 0.44 m RMS (0.79 peak).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from auvmj import scenario as S
from auvmj.sim.disturbance import orbital_acceleration_sequence, orbital_velocity_sequence, wave_components
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import build_model, episode_config
from auvmj.vehicle import prestero as P
from auvmj.vehicle import remus100 as R
from controllers.depth import DepthLoop
from controllers.discrete import DiscreteController

from .conftest import CONTROL_DT, DEPTH_CHANGE_S, run_mujoco, run_reference

REPO = Path(__file__).resolve().parents[2]
DURATION_S = DEPTH_CHANGE_S
SCENARIO = dataclasses.replace(S.load(REPO / "scenarios" / "remus100_depth_change_waves.toml"), duration_s=DURATION_S)
SEA, SEED, SPEED = SCENARIO.disturbance, SCENARIO.seed, SCENARIO.cruise_speed_m_s
# The card's figures (models/remus100/README.md, "Waves"): the testbed against the reference with the along-path
# acceleration and with the local one; the former treatment (opt.wind only) against the local one; the waves' effect
STATED = {
    "along_path": {"pitch_rms_deg": 0.047, "pitch_peak_deg": 0.16, "depth_rms_m": 0.0059, "depth_peak_m": 0.0080},
    "local": {"pitch_rms_deg": 0.72, "pitch_peak_deg": 1.81, "depth_rms_m": 0.036, "depth_peak_m": 0.055},
    "former": {"pitch_rms_deg": 6.61, "pitch_peak_deg": 21.8, "depth_rms_m": 0.220, "depth_peak_m": 0.455},
    "waves_effect": {"pitch_rms_deg": 3.55, "pitch_peak_deg": 11.5, "depth_rms_m": 0.437, "depth_peak_m": 0.786},
}


class SeaFlow:
    """The water's (v_x, v_z[, a_x, a_z]) at the vehicle, earth frame with z down, at the RK4 stages of a 10 ms
    step (t_k and t_k + 5 ms): the components of the testbed's own sequences, computed once for all stages."""

    def __init__(self, acceleration: bool, along_path: bool = False):
        c = wave_components(SEA, SEED, forward_speed_m_s=SPEED, gravity_m_s2=9.81, moment_per_slope_Nm=0.0)
        speed = c["amplitude_m"] * c["w"] * np.exp(-c["k"] * SEA.waves_depth_m)
        heading = math.cos(math.radians(SEA.waves_heading_deg))
        t = np.arange(int(round(2 * DURATION_S / CONTROL_DT)) + 2) * (CONTROL_DT / 2)
        phi = np.outer(t, c["encounter"]) + c["phase"]
        cs, sn = np.cos(phi), np.sin(phi)
        columns = [heading * cs @ speed, sn @ speed]  # v_x; v_z down = -(-sin) (the sequence's z is up)
        # the local acceleration (d/dt at a fixed point: the wave frequency), or along the vehicle's path (the
        # encounter frequency: the acceleration of the frame that moves with the water the vehicle is in)
        rate = speed * (c["encounter"] if along_path else c["w"])
        if acceleration:
            columns += [-heading * sn @ rate, cs @ rate]
        self.values = np.column_stack(columns)

    def __call__(self, t: float):
        return tuple(self.values[int(round(t / (CONTROL_DT / 2)))])


def _difference(a, b) -> dict[str, float]:
    """Pitch and depth of two runs' rows (column 5 pitch, rad; 4 depth, m), each from its start: RMS and peak."""
    pitch = np.degrees((a[:, 5] - a[0, 5]) - (b[:, 5] - b[0, 5]))
    depth = (a[:, 4] - a[0, 4]) - (b[:, 4] - b[0, 4])
    return {"pitch_rms_deg": float(np.sqrt(np.mean(pitch**2))), "pitch_peak_deg": float(np.max(np.abs(pitch))),
            "depth_rms_m": float(np.sqrt(np.mean(depth**2))), "depth_peak_m": float(np.max(np.abs(depth)))}


def test_the_flow_functions_are_the_testbeds_sequences():
    steps, dt = 40, 0.5  # the sequences sampled every 0.5 s (their sample i is at i dt)
    wind = orbital_velocity_sequence(SEA, SEED, steps=steps, dt=dt, forward_speed_m_s=SPEED, gravity_m_s2=9.81)
    accel = orbital_acceleration_sequence(SEA, SEED, steps=steps, dt=dt, forward_speed_m_s=SPEED, gravity_m_s2=9.81)
    flow = SeaFlow(acceleration=True)
    for i in range(steps):
        assert flow(i * dt) == pytest.approx((wind[i, 0], -wind[i, 2], accel[i, 0], -accel[i, 2]), abs=1e-12)
    # met at rest (no Doppler shift) the acceleration is the velocity's time derivative
    rest = dict(forward_speed_m_s=0.0, gravity_m_s2=9.81)
    v = orbital_velocity_sequence(SEA, SEED, steps=2000, dt=0.01, **rest)
    a = orbital_acceleration_sequence(SEA, SEED, steps=2000, dt=0.01, **rest)
    assert a[1:-1] == pytest.approx(np.gradient(v, 0.01, axis=0)[1:-1], abs=2e-4)
    assert np.std(a[:, 2]) > 0.1  # m/s^2: the sea does accelerate the water


@pytest.fixture(scope="module")
def model():
    return build_model(SCENARIO)


def _rows(episode) -> np.ndarray:
    """An episode's control-step observations as the reference's rows: depth (m, earth frame) and pitch (rad)."""
    o = episode.observed
    rows = np.zeros((o["t"].size, 7))
    rows[:, 0], rows[:, 4], rows[:, 5] = o["t"], o["depth"], o["theta"]
    return rows


@pytest.fixture(scope="module")
def testbed(model):
    """The shipped wave scenario's first 20 s in the testbed (the dm_control loop, as ``auvmj run`` runs it)."""
    return _rows(run_episode(episode_config(SCENARIO), model=model))


def shipped_autopilot(model, pitch0: float, plane0: float):
    """The shipped scenario's controllers (its lead, sampled as the testbed samples it, and its depth loop) as an
    ``autopilot(t, y)`` of the conftest runners, y = (u, w, q, depth, theta, plane) absolute: pitch and depth
    observed from the trim (``pitch0``, the trim depth), the command about the trim plane angle ``plane0`` (rad)."""
    loop = SCENARIO.depth_loop
    lead = DiscreteController(SCENARIO.controller.make(), CONTROL_DT, limit=model.deflection_limit_rad,
                              anti_windup=SCENARIO.controller.anti_windup)
    outer = DepthLoop(loop.kp_rad_per_m, loop.ki_rad_per_m_s, math.radians(loop.pitch_limit_deg), CONTROL_DT)
    lead.reset()
    depth_step = SCENARIO.reference.amplitude_m  # m below the trim depth from t = 0

    def autopilot(_t, y):
        pitch_ref = outer.step(depth_step, y[3] - R.DEFAULT_DEPTH_M)
        return plane0 + lead.step(pitch_ref, y[4] - pitch0, y[2])

    return autopilot


@pytest.fixture(scope="module")
def reference(model, remus, realised):
    """The reference flying the shipped scenario's controllers from its own trim in the sea ``flow`` (a SeaFlow);
    each flown once."""
    trim = P.trim(realised, SPEED)
    runs = {}

    def fly(name: str, flow):
        if name not in runs:
            runs[name] = run_reference(realised, duration=DURATION_S, servo=remus.design.servo, flow=flow,
                                       autopilot=shipped_autopilot(model, trim.theta_rad, trim.delta_rad))
        return runs[name]

    return fly


def test_the_testbed_in_waves_is_the_reference_with_the_along_path_acceleration(testbed, reference):
    d = _difference(testbed, reference("along_path", SeaFlow(True, along_path=True)))
    assert d == pytest.approx(STATED["along_path"], rel=0.05), d
    assert d["pitch_rms_deg"] < 0.1 and d["depth_peak_m"] < 0.015, d  # the task's bound: about 0.1 deg RMS


def test_what_is_left_is_the_doppler_part_against_the_local_acceleration(testbed, reference):
    """The reference with the local acceleration (the table's "with it" of the former card) differs from the one
    along the path by the Doppler shift of the acceleration only; the testbed is a tenth of the velocity-only
    error from it."""
    local = reference("local", SeaFlow(True))
    d = _difference(testbed, local)
    assert d == pytest.approx(STATED["local"], rel=0.05), d
    assert d["pitch_rms_deg"] < 0.15 * STATED["former"]["pitch_rms_deg"], d


def test_leaving_the_acceleration_out_cost_more_than_the_waves_do(model, remus, reference):
    """The former treatment, by hand: MuJoCo given the orbital velocity as opt.wind each physics step and nothing
    else. Against the reference with the acceleration its error is nearly twice the waves' own pitch response (test
    below); against the reference with the velocity only it is 0.10 deg RMS (0.25 peak), 0.005 m (0.007 peak): what it
    left out is the acceleration."""
    steps = int(round(DURATION_S / 0.001))
    wind = orbital_velocity_sequence(SEA, SEED, steps=steps, dt=0.001, forward_speed_m_s=SPEED, gravity_m_s2=9.81)
    former = run_mujoco(remus, None, DURATION_S, wind=wind,
                        autopilot=shipped_autopilot(model, remus.trim.pitch_rad, remus.trim.plane_rad))
    d = _difference(former, reference("local", SeaFlow(True)))
    assert d == pytest.approx(STATED["former"], rel=0.05), d
    assert d["pitch_rms_deg"] > 1.5 * STATED["waves_effect"]["pitch_rms_deg"]
    same = _difference(former, reference("velocity_only", SeaFlow(False)))
    assert same["pitch_rms_deg"] < 0.15 and same["depth_peak_m"] < 0.015, same


def test_the_waves_own_effect_in_the_testbed(model, testbed):
    """Run in waves minus in still water (the same scenario without its sea): mostly the depth loop answering the
    water's own heave (the vehicle is carried up and down with the water)."""
    calm = _rows(run_episode(episode_config(dataclasses.replace(SCENARIO, disturbance=S.DisturbanceSpec())),
                             model=model))
    d = _difference(testbed, calm)
    assert d == pytest.approx(STATED["waves_effect"], rel=0.05), d
