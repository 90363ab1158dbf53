"""Shared REMUS 100 fixtures: the MuJoCo vehicle built once per speed, and runners for the manoeuvres that the
MuJoCo model and the numpy reference both fly."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from auvmj.vehicle import prestero
from auvmj.vehicle import remus100 as R

CONTROL_DT = 0.01  # s: the depth autopilot's period (both models)


@pytest.fixture(scope="session")
def remus():
    return R.build_remus100(1.5)


@pytest.fixture(scope="session")
def realised(remus):
    return R.realised_terms(remus.design)


def run_mujoco(r, plane_cmd, duration, autopilot=None, wind=None):
    """Fly the MuJoCo model from its trim: ``plane_cmd(t)`` (rad, absolute) or ``autopilot(t, y)`` with y = (u, w,
    q, depth, theta, plane) every CONTROL_DT; ``wind``: the water's velocity per physics step (``opt.wind``, as the
    testbed set it before it flew waves in the water's frame, (steps, 3)). Returns rows (t, u, w, q, depth, theta, plane) every CONTROL_DT."""
    m, d = r.trim_data()
    adr = {n: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)]) for n in R.SENSORS}
    sd = d.sensordata
    per = int(round(CONTROL_DT / m.opt.timestep))
    n = int(round(duration / CONTROL_DT))
    out = np.empty((n + 1, 7))

    def y():
        v = adr["body_velocity"]
        return (sd[v], -sd[v + 2], sd[adr["pitch_rate"]], sd[adr["depth"] + 2], sd[adr["pitch"]],
                sd[adr["stern_plane_angle"]])

    out[0] = (0.0, *y())
    for k in range(n):
        t = k * CONTROL_DT
        d.ctrl[0] = autopilot(t, out[k, 1:]) if autopilot else plane_cmd(t)
        if wind is None:
            mujoco.mj_step(m, d, nstep=per)
        else:
            for i in range(k * per, (k + 1) * per):
                m.opt.wind[:] = wind[i]
                mujoco.mj_step(m, d)
        out[k + 1] = ((k + 1) * CONTROL_DT, *y())
    return out


def run_reference(c, plane_seq=None, duration=0.0, autopilot=None, servo=None, speed=1.5, depth0=R.DEFAULT_DEPTH_M,
                  flow=None):
    """The numpy reference from its own trim: ``plane_seq[k]`` (rad, absolute) held over CONTROL_DT step k, or an
    ``autopilot`` behind a servo model (rate limit then first-order lag, as the MuJoCo servo). RK4, 10 ms;
    ``flow(t)``: the water's (v_x, v_z, a_x, a_z) as ``prestero.simulate`` takes it."""
    t0 = prestero.trim(c, speed)
    x = np.array([t0.u_m_s, t0.w_m_s, 0.0, 0.0, depth0, t0.theta_rad])
    n = len(plane_seq) if plane_seq is not None else int(round(duration / CONTROL_DT))
    out = np.empty((n + 1, 7))
    delta, cmd_slewed = t0.delta_rad, t0.delta_rad
    out[0] = (0.0, x[0], x[1], x[2], x[4], x[5], delta)
    sub = 1
    for k in range(n):
        if autopilot is None:
            delta = plane_seq[k]
            seq = [delta] * sub
        else:
            cmd = autopilot(k * CONTROL_DT, out[k, 1:])
            seq = []
            h = CONTROL_DT / sub
            for _ in range(sub):  # servo: slew-limited command, then the exact first-order lag
                step = servo.rate_limit_rad_s * h
                cmd_slewed += min(max(cmd - cmd_slewed, -step), step)
                delta = cmd_slewed + (delta - cmd_slewed) * math.exp(-h / servo.time_constant_s)
                seq.append(delta)
        x = prestero.simulate(c, x, seq, t0.thrust_n, CONTROL_DT / sub, flow=flow, t0=k * CONTROL_DT)[-1]
        out[k + 1] = ((k + 1) * CONTROL_DT, x[0], x[1], x[2], x[4], x[5], delta)
    return out


depth_autopilot = prestero.depth_autopilot  # the card's manoeuvres' autopilot


DEPTH_CHANGE_S = 20.0  # the 5 m depth change both models fly (4.4 m reached in 20 s)


@pytest.fixture(scope="session")
def depth_change(remus, realised):
    """The 5 m depth change in still water: (MuJoCo, reference with the realised terms), flown once."""
    target = R.DEFAULT_DEPTH_M + 5.0
    mj = run_mujoco(remus, None, DEPTH_CHANGE_S, autopilot=depth_autopilot(remus.trim.plane_rad, target))
    return mj, depth_change_reference(remus, realised)


# What the MuJoCo runs are asserted within of the reference with the realised terms (largest error over the run as a
# share of the reference's excursion; speed relative): tests/vehicle/test_remus100_dynamics.py derives them.
DOUBLET_TOLERANCE = {"pitch": 0.03, "depth": 0.03, "speed": 0.002}
DEPTH_CHANGE_TOLERANCE = {"depth": 0.005, "pitch": 0.02, "plane": 0.05, "speed": 0.002}


def compare(mj, ref) -> dict[str, float]:
    """Largest difference over the run of depth, pitch and plane (each from its start) as a share of the
    reference's excursion, and of the speed relative to the reference's."""
    out = {}
    for name, i in (("depth", 4), ("pitch", 5), ("plane", 6)):
        exc = np.max(abs(ref[:, i] - ref[0, i]))
        out[name] = float(np.max(abs((mj[:, i] - mj[0, i]) - (ref[:, i] - ref[0, i]))) / exc)
    s_mj, s_ref = np.hypot(mj[:, 1], mj[:, 2]), np.hypot(ref[:, 1], ref[:, 2])
    out["speed"] = float(np.max(abs(s_mj / s_ref - 1.0)))
    return out


def doublet_reference(r, c, mj):
    """The reference ``c`` flown with the plane angles of the MuJoCo doublet ``mj`` about its own trim."""
    seq = prestero.trim(c, 1.5).delta_rad + (0.5 * (mj[:-1, 6] + mj[1:, 6]) - r.trim.plane_rad)
    return run_reference(c, seq)


def depth_change_reference(r, c):
    """The reference ``c`` flying the 5 m depth change behind the servo model, from its own trim."""
    return run_reference(c, duration=DEPTH_CHANGE_S, autopilot=depth_autopilot(prestero.trim(c, 1.5).delta_rad,
                                                                               R.DEFAULT_DEPTH_M + 5.0),
                         servo=r.design.servo)


@pytest.fixture(scope="session")
def doublet(remus, realised):
    """The +-10 deg plane doublet (1 s + 1 s, 6 s, open loop): (MuJoCo, reference with the realised terms)."""
    ten = math.radians(10.0)

    def plane(time):
        return remus.trim.plane_rad + (ten if time < 1.0 else (-ten if time < 2.0 else 0.0))

    mj = run_mujoco(remus, plane, 6.0)
    return mj, doublet_reference(remus, realised, mj)
