"""What the testbed leaves out of the waves on REMUS 100, measured: the water's own acceleration.

The testbed gives MuJoCo's fluid model the waves' orbital velocity as the water's velocity (``opt.wind``) each
physics step; the fluid model has no acceleration term, so the Froude-Krylov force rho V a and the added mass's
reaction to the accelerating water, M_A (a + q (-w_c, u_c)), are not applied (``prestero.flow_forces`` derives
them: at q = 0, X = (rho V - X_udot) a_x, Z = (rho V - Z_wdot) a_z, M = -M_wdot a_z). The numpy reference with the
realised terms flies the same autopilot in the wave scenario's sea state (Hs 1 m, Tp 8 s, Pierson-Moskowitz,
head seas, 5 m, seed 0) with and without them, beside the testbed's run: the first 20 s of a 5 m depth change.

Measured: the reference without the acceleration reproduces the testbed (pitch 0.12 deg RMS, 0.27 peak; depth
0.005 m RMS, 0.008 peak); with it, the testbed's error is pitch 4.86 deg RMS, 13.5 deg peak, depth 0.130 m RMS,
0.348 m peak (the model card's figures), and the waves' own pitch response, 6.2 deg RMS in the testbed, is
3.1 deg RMS: the testbed doubles it. The acceleration is the local one (d/dt at a fixed point, the wave
frequency; ``orbital_acceleration_sequence``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from auvmj.scenario import DisturbanceSpec
from auvmj.sim.disturbance import orbital_acceleration_sequence, orbital_velocity_sequence, wave_components
from auvmj.vehicle import prestero as P
from auvmj.vehicle import remus100 as R

from .conftest import CONTROL_DT, DEPTH_CHANGE_S, depth_autopilot, run_mujoco, run_reference

DURATION_S = DEPTH_CHANGE_S
SEA = DisturbanceSpec(waves_significant_height_m=1.0, waves_peak_period_s=8.0, waves_depth_m=5.0,
                      waves_heading_deg=180.0)  # scenarios/remus100_depth_change_waves.toml's sea
SEED, SPEED = 0, 1.5
# The card's figures (models/remus100/README.md, "Waves"): the testbed against the reference with the acceleration
STATED = {"pitch_rms_deg": 4.86, "pitch_peak_deg": 13.5, "depth_rms_m": 0.130, "depth_peak_m": 0.348}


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
def runs(remus, realised, depth_change):
    target = R.DEFAULT_DEPTH_M + 5.0
    steps = int(round(DURATION_S / 0.001))
    wind = orbital_velocity_sequence(SEA, SEED, steps=steps, dt=0.001, forward_speed_m_s=SPEED, gravity_m_s2=9.81)
    testbed = run_mujoco(remus, None, DURATION_S, autopilot=depth_autopilot(remus.trim.plane_rad, target), wind=wind)
    d0 = P.trim(realised, SPEED).delta_rad

    def reference(flow):
        return run_reference(realised, duration=DURATION_S, autopilot=depth_autopilot(d0, target),
                             servo=remus.design.servo, flow=flow)

    return {"testbed": testbed, "calm": depth_change[1], "velocity": reference(SeaFlow(False)),
            "full": reference(SeaFlow(True))}


def test_the_reference_without_the_acceleration_is_the_testbed(runs):
    d = _difference(runs["testbed"], runs["velocity"])
    assert d["pitch_peak_deg"] < 0.4 and d["depth_peak_m"] < 0.015, d  # measured 0.27 deg, 0.008 m


def test_the_testbeds_error_in_waves_is_the_card_s(runs):
    d = _difference(runs["testbed"], runs["full"])
    assert d == pytest.approx(STATED, rel=0.05), d
    # the waves' own pitch response, testbed against the full equations: about twice (6.2 against 3.1 deg RMS)
    testbed, full = _difference(runs["testbed"], runs["calm"]), _difference(runs["full"], runs["calm"])
    assert 1.7 < testbed["pitch_rms_deg"] / full["pitch_rms_deg"] < 2.3, (testbed, full)


def test_the_water_frame_carries_the_acceleration_natively(remus, realised, runs):
    """The card's native route: MuJoCo flown in the frame of the water (opt.wind = 0, opt.gravity = g - a each
    physics step, a the flow's acceleration along the path), the autopilot reading the earth-frame depth (the
    model's plus the water's displacement). It is the reference with the along-path acceleration (measured 0.054
    deg RMS, 0.006 m), and a fifth of today's error from the reference with the local one (0.96 deg RMS, 2.3 peak)."""
    m, d = remus.trim_data()
    flow = SeaFlow(True, along_path=True)
    per, n = int(round(CONTROL_DT / m.opt.timestep)), round(DURATION_S / CONTROL_DT)
    c = wave_components(SEA, SEED, forward_speed_m_s=SPEED, gravity_m_s2=9.81, moment_per_slope_Nm=0.0)
    speed = c["amplitude_m"] * c["w"] * np.exp(-c["k"] * SEA.waves_depth_m)
    t = (np.arange(n * per) + 0.5) * m.opt.timestep  # mid-step: the acceleration held over each step
    phi = np.outer(t, c["encounter"]) + c["phase"]
    accel = np.column_stack([-math.cos(math.radians(SEA.waves_heading_deg)) * np.sin(phi) @ (speed * c["encounter"]),
                             -np.cos(phi) @ (speed * c["encounter"])])  # earth x forward, z up
    g0 = m.opt.gravity.copy()
    v0 = flow(0.0)
    joint = {j: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ("surge", "heave")}
    slides = np.array([m.jnt_axis[joint[j]][[0, 2]] for j in ("surge", "heave")])
    d.qvel[:2] -= np.linalg.solve(slides.T, [v0[0], -v0[1]])  # the velocity relative to the water (z up)
    mujoco.mj_forward(m, d)
    sensor = {k: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, k)]) for k in R.SENSORS}

    def earth_depth(time):  # the model's depth plus the water's displacement (down) since t = 0
        return d.sensordata[sensor["depth"] + 2] - (speed / c["encounter"]) @ (
            np.cos(c["encounter"] * time + c["phase"]) - np.cos(c["phase"]))

    ap = depth_autopilot(remus.trim.plane_rad, R.DEFAULT_DEPTH_M + 5.0)
    rows = [(d.sensordata[sensor["pitch"]], earth_depth(0.0))]
    for k in range(n):
        y = (0.0, 0.0, d.sensordata[sensor["pitch_rate"]], rows[-1][1], rows[-1][0], 0.0)
        d.ctrl[0] = ap(k * CONTROL_DT, y)
        for i in range(k * per, (k + 1) * per):
            m.opt.gravity[:] = g0 - (accel[i, 0], 0.0, accel[i, 1])
            mujoco.mj_step(m, d)
        rows.append((d.sensordata[sensor["pitch"]], earth_depth((k + 1) * CONTROL_DT)))
    water = np.zeros((n + 1, 7))
    water[:, 5], water[:, 4] = np.array(rows).T
    d0 = P.trim(realised, SPEED).delta_rad
    path = run_reference(realised, duration=DURATION_S, autopilot=depth_autopilot(d0, R.DEFAULT_DEPTH_M + 5.0),
                         servo=remus.design.servo, flow=flow)
    native = _difference(water, path)
    assert native["pitch_rms_deg"] < 0.1 and native["depth_peak_m"] < 0.015, native
    local = _difference(water, runs["full"])
    assert local["pitch_rms_deg"] < 0.3 * STATED["pitch_rms_deg"], local
