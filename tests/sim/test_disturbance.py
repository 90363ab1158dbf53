"""The frame that moves with the water (``auvmj.sim.disturbance.water_frame``) against its closed forms.

The orbital velocity of a component, a w e^(-kd) cos(w_e t + p) (horizontal, times cos(heading)) and
-a w e^(-kd) sin(w_e t + p) (vertical, up), integrates and differentiates in closed form at the encounter frequency
w_e: those sums are the references, computed here from ``wave_components`` without the module's sequences.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvmj.scenario import DisturbanceSpec
from auvmj.sim.disturbance import orbital_velocity_sequence, wave_components, water_frame

SEA = DisturbanceSpec(waves_significant_height_m=1.0, waves_peak_period_s=8.0, waves_depth_m=5.0,
                      waves_heading_deg=180.0)  # scenarios/remus100_depth_change_waves.toml's sea
SEED, SPEED, G, DT, STEPS = 0, 1.5, 9.81, 0.001, 4000


@pytest.fixture(scope="module")
def frame():
    return water_frame(SEA, SEED, steps=STEPS, dt=DT, forward_speed_m_s=SPEED, gravity_m_s2=G)


@pytest.fixture(scope="module")
def closed_form():
    """Per component: the velocity amplitude A (m/s), encounter frequency w_e (rad/s), phase p (rad), heading."""
    c = wave_components(SEA, SEED, forward_speed_m_s=SPEED, gravity_m_s2=G, moment_per_slope_Nm=0.0)
    return (c["amplitude_m"] * c["w"] * np.exp(-c["k"] * SEA.waves_depth_m), c["encounter"], c["phase"],
            math.cos(math.radians(SEA.waves_heading_deg)))


def test_the_frames_velocity_is_the_orbital_velocity_at_every_step_boundary(frame):
    """A frame accelerating as ``acceleration`` from ``start_velocity`` is at the orbital velocity after each step."""
    assert frame.displacement.shape == (STEPS + 1, 3) and frame.acceleration.shape == (STEPS, 3)
    v = orbital_velocity_sequence(SEA, SEED, steps=STEPS + 1, dt=DT, forward_speed_m_s=SPEED, gravity_m_s2=G)
    assert np.array_equal(frame.start_velocity, v[0])
    assert np.allclose(v[0] + np.cumsum(frame.acceleration, axis=0) * DT, v[1:], rtol=0, atol=1e-12)
    assert not frame.start_velocity.flags.writeable and not frame.acceleration.flags.writeable


def test_the_acceleration_is_the_flows_along_the_path(frame, closed_form):
    """d/dt at the encounter frequency (the path), at mid-step: -cos(h) sum A w_e sin(phi), -sum A w_e cos(phi); the
    wave frequency's (the local acceleration at a fixed point) differs from it by the Doppler shift."""
    amplitude, encounter, phase, heading = closed_form
    t = (np.arange(STEPS) + 0.5) * DT
    phi = np.outer(t, encounter) + phase
    along = np.column_stack([-heading * np.sin(phi) @ (amplitude * encounter), -np.cos(phi) @ (amplitude * encounter)])
    assert frame.acceleration[:, [0, 2]] == pytest.approx(along, abs=1e-6)
    assert np.all(frame.acceleration[:, 1] == 0.0) and np.std(frame.acceleration[:, 2]) > 0.1  # m/s^2


def test_the_displacement_is_the_integral_of_the_orbital_velocity(frame, closed_form):
    """sum A / w_e (sin(phi) - sin(p)) cos(h) horizontally, sum A / w_e (cos(phi) - cos(p)) up: the water's own
    excursion, tenths of a metre at 5 m in this sea; the trapezoid sum is off it by (w dt)^2 / 12 of it (3e-8 m here)."""
    amplitude, encounter, phase, heading = closed_form
    t = np.arange(STEPS + 1) * DT
    phi = np.outer(t, encounter) + phase
    x = heading * (np.sin(phi) - np.sin(phase)) @ (amplitude / encounter)
    z = (np.cos(phi) - np.cos(phase)) @ (amplitude / encounter)
    assert frame.displacement[:, 0] == pytest.approx(x, abs=1e-7)
    assert frame.displacement[:, 2] == pytest.approx(z, abs=1e-7)
    assert frame.displacement[0].tolist() == [0.0, 0.0, 0.0] and np.ptp(z) > 0.1  # m


def test_a_calm_sea_is_the_earth_frame():
    calm = water_frame(DisturbanceSpec(), SEED, steps=10, dt=DT, forward_speed_m_s=SPEED, gravity_m_s2=G)
    assert not calm.start_velocity.any() and not calm.acceleration.any() and not calm.displacement.any()
