"""The pitch moment a scenario's ``[disturbance]`` puts on the hull, precomputed for a whole episode.

The moment (N m, positive nose up) is the sum of:

- ``constant_Nm``;
- ``sine_Nm sin(2 pi t / sine_period_s + sine_phase_deg)``;
- band-limited random noise of RMS ``random_rms_Nm``: white Gaussian noise through a first-order
  low-pass at ``random_corner_hz``, discretised exactly at the physics step (an AR(1) process,
  ``y_i = a y_(i-1) + sqrt(1 - a^2) w_i``, ``a = exp(-2 pi f_c dt)``, started in its stationary state,
  so its variance is exactly 1 before scaling to the RMS);
- waves: a sea of significant height Hs and peak period Tp with a Pierson-Moskowitz spectrum (ITTC
  form, Hs and Tp) or JONSWAP (gamma = 3.3, normalised as in DNV-RP-C205), split into
  :data:`WAVE_COMPONENTS` components of random frequency within equal bins over
  [:data:`WAVE_BAND`] x the peak frequency, each of amplitude ``sqrt(2 S(w) dw)`` and random phase;
  deep water, ``k = w^2 / g``; each component's pitch moment is ``moment_per_slope x k x
  exp(-k depth) x amplitude`` at the encounter frequency ``w - k U cos(heading)``.

It is sampled at the physics rate: sample i is the moment held over physics step i, ``[i dt, (i+1) dt)``.
The random elements draw from the ``random_moment``, ``wave_phases`` and ``wave_frequencies`` streams of
the scenario seed (:mod:`auvmj.sim.streams`). The moment reaches the physics through the model's
``disturbance`` motor on the pitch joint (never a Python force): see :mod:`auvmj.vehicle.calibration`.

Sources: Pierson, W. J. and Moskowitz, L. (1964), J. Geophys. Res. 69(24); Hasselmann, K. et al.
(1973), JONSWAP, Dtsch. Hydrogr. Z. A8(12); DNV-RP-C205 (2010), Environmental conditions and
environmental loads, section 3.5; the default moment per slope: ``models/auv_pitch/README.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auvmj.errors import InputError
from auvmj.scenario import DisturbanceSpec
from auvmj.sim.streams import generators

WAVE_COMPONENTS = 256
WAVE_BAND = (0.5, 5.0)  # x the peak frequency: 99.8 % of a Pierson-Moskowitz sea's variance
JONSWAP_GAMMA = 3.3
_CHUNK = 8192  # time samples per block of the wave sum (bounds memory to ~16 MB)


def wave_spectrum(w: np.ndarray, hs: float, tp: float, name: str = "pierson_moskowitz") -> np.ndarray:
    """Elevation spectrum S(w) (m^2 s/rad) at angular frequencies ``w`` (rad/s)."""
    w = np.asarray(w, dtype=float)
    wp = 2.0 * math.pi / tp
    s = 5.0 / 16.0 * hs**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (wp / w) ** 4)
    if name == "jonswap":
        sigma = np.where(w <= wp, 0.07, 0.09)
        s = (1.0 - 0.287 * math.log(JONSWAP_GAMMA)) * s * JONSWAP_GAMMA ** np.exp(-((w - wp) ** 2) / (2 * sigma**2 * wp**2))
    return s


def wave_components(spec: DisturbanceSpec, seed: int, *, forward_speed_m_s: float, gravity_m_s2: float,
                    moment_per_slope_Nm: float) -> dict[str, np.ndarray]:
    """The sea's components: wave frequency ``w``, wave number ``k``, elevation ``amplitude_m``, encounter
    frequency ``encounter``, pitch-moment amplitude ``moment_Nm``, phase ``phase`` (rad).

    A sea whose spectrum or frequencies are beyond a float (``waves_significant_height_m = 1e300``,
    ``waves_peak_period_s = 1e-300``) is one :class:`~auvmj.errors.InputError` naming both keys."""
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            c = _components(spec, seed, forward_speed_m_s=forward_speed_m_s, gravity_m_s2=gravity_m_s2,
                            moment_per_slope_Nm=moment_per_slope_Nm)
        finite = all(np.all(np.isfinite(v)) for v in c.values())
    except OverflowError:  # Python's float ** and math.exp raise where numpy gives inf
        finite = False
    if not finite:
        raise InputError(
            f"disturbance: waves_significant_height_m = {spec.waves_significant_height_m:g} m with "
            f"waves_peak_period_s = {spec.waves_peak_period_s:g} s is a sea beyond a float (its spectrum, "
            "frequencies or moment overflow): give a sea's height in metres and its peak period in seconds")
    return c


def _components(spec: DisturbanceSpec, seed: int, *, forward_speed_m_s: float, gravity_m_s2: float,
                moment_per_slope_Nm: float) -> dict[str, np.ndarray]:
    streams = generators(seed)
    wp = 2.0 * math.pi / spec.waves_peak_period_s
    edges = np.linspace(WAVE_BAND[0] * wp, WAVE_BAND[1] * wp, WAVE_COMPONENTS + 1)
    dw = np.diff(edges)
    w = edges[:-1] + dw * streams["wave_frequencies"].random(WAVE_COMPONENTS)
    phase = 2.0 * math.pi * streams["wave_phases"].random(WAVE_COMPONENTS)
    amplitude = np.sqrt(2.0 * wave_spectrum(w, spec.waves_significant_height_m, spec.waves_peak_period_s,
                                            spec.waves_spectrum) * dw)
    k = w * w / gravity_m_s2
    encounter = w - k * forward_speed_m_s * math.cos(math.radians(spec.waves_heading_deg))
    moment = moment_per_slope_Nm * k * np.exp(-k * spec.waves_depth_m) * amplitude
    return {"w": w, "k": k, "amplitude_m": amplitude, "encounter": encounter, "moment_Nm": moment, "phase": phase}


def _sum_of_cosines(t: np.ndarray, amplitude: np.ndarray, frequency: np.ndarray, phase: np.ndarray) -> np.ndarray:
    out = np.empty(t.size)
    for start in range(0, t.size, _CHUNK):
        block = t[start : start + _CHUNK]
        out[start : start + block.size] = np.cos(np.outer(block, frequency) + phase) @ amplitude
    return out


def moment_sequence(spec: DisturbanceSpec, seed: int, *, steps: int, dt: float, forward_speed_m_s: float,
                    gravity_m_s2: float, moment_per_slope_Nm: float) -> np.ndarray:
    """The moment (N m) held over each of ``steps`` physics steps of ``dt`` s from t = 0."""
    t = np.arange(int(steps)) * float(dt)
    m = np.full(t.size, float(spec.constant_Nm))
    if spec.sine_Nm:
        m += spec.sine_Nm * np.sin(2.0 * math.pi * t / spec.sine_period_s + math.radians(spec.sine_phase_deg))
    if spec.random_rms_Nm:
        a = math.exp(-2.0 * math.pi * spec.random_corner_hz * dt)
        from scipy.signal import lfilter

        white = generators(seed)["random_moment"].standard_normal(t.size)
        y0 = white[0]
        drive = math.sqrt(1.0 - a * a) * white
        drive[0] = y0  # start in the stationary state (variance 1)
        m += spec.random_rms_Nm * lfilter([1.0], [1.0, -a], drive)
    if spec.waves_significant_height_m:
        c = wave_components(spec, seed, forward_speed_m_s=forward_speed_m_s, gravity_m_s2=gravity_m_s2,
                            moment_per_slope_Nm=moment_per_slope_Nm)
        m += _sum_of_cosines(t, c["moment_Nm"], c["encounter"], c["phase"])
    return m


def wave_elevation(spec: DisturbanceSpec, seed: int, t: np.ndarray, *, forward_speed_m_s: float,
                   gravity_m_s2: float) -> np.ndarray:
    """The surface elevation (m) the vehicle meets at the times ``t`` (same components as the moment)."""
    c = wave_components(spec, seed, forward_speed_m_s=forward_speed_m_s, gravity_m_s2=gravity_m_s2,
                        moment_per_slope_Nm=0.0)
    return _sum_of_cosines(np.asarray(t, dtype=float), c["amplitude_m"], c["encounter"], c["phase"])


def orbital_velocity_sequence(spec: DisturbanceSpec, seed: int, *, steps: int, dt: float, forward_speed_m_s: float,
                              gravity_m_s2: float) -> np.ndarray:
    """The waves' orbital velocity (m/s) at the vehicle, held over each of ``steps`` physics steps, as MuJoCo's
    ``opt.wind`` (world frame, x forward, z up): the flow the fluid model subtracts from the body's velocity,
    so the waves act through the hydrodynamics (their Munk moment, lift and drag), not as a moment.

    The same components as :func:`moment_sequence` (seed, spectrum, encounter frequency): deep water,
    elevation a cos(phi), horizontal orbital velocity a w e^(-k d) cos(phi) along the waves' direction
    (projected on the vehicle's axis by cos(heading): head seas, 180 deg, run against it) and vertical
    -a w e^(-k d) sin(phi) (the surface's own rate at d = 0), phi = w_e t + phase. Uniform over the hull (a 1.6 m vehicle in waves of tens of
    metres). Its own acceleration (Froude-Krylov and its added-mass force) is not in it: :func:`water_frame` flies the
    vehicle in the frame that moves with this velocity, which carries it."""
    return _orbital_sequence(spec, seed, steps=steps, dt=dt, forward_speed_m_s=forward_speed_m_s,
                             gravity_m_s2=gravity_m_s2, power=1, phase_shift=0.0)


def orbital_acceleration_sequence(spec: DisturbanceSpec, seed: int, *, steps: int, dt: float,
                                  forward_speed_m_s: float, gravity_m_s2: float) -> np.ndarray:
    """The waves' orbital acceleration (m/s^2) at the vehicle's station, held over each of ``steps`` physics
    steps, world frame as :func:`orbital_velocity_sequence` (x forward, z up): the water's own acceleration,
    d/dt at a fixed point (the wave frequency w, not the encounter frequency: linear waves, where the material
    derivative is the local one), of the velocity that function gives. It is what the Froude-Krylov force
    rho V a and the added-mass reaction A a of the flow act with (MuJoCo's fluid model has no acceleration term).
    The testbed applies the acceleration along the vehicle's path instead (:func:`water_frame`, the encounter
    frequency); ``models/remus100/README.md`` measures the difference against a reference with this one."""
    return _orbital_sequence(spec, seed, steps=steps, dt=dt, forward_speed_m_s=forward_speed_m_s,
                             gravity_m_s2=gravity_m_s2, power=2, phase_shift=0.5 * math.pi)


def _orbital_sequence(spec: DisturbanceSpec, seed: int, *, steps: int, dt: float, forward_speed_m_s: float,
                      gravity_m_s2: float, power: int, phase_shift: float) -> np.ndarray:
    """The orbital velocity (``power`` 1, ``phase_shift`` 0) or its time derivative at a fixed point, the
    acceleration (``power`` 2, ``phase_shift`` pi/2: d/dt of cos(phi) is w cos(phi + pi/2)), world frame:
    horizontal a w^power e^(-k d) cos(phi + shift) along the waves (times cos(heading)), vertical the same
    a quarter period later."""
    t = np.arange(int(steps)) * float(dt)
    out = np.zeros((t.size, 3))
    if not spec.waves_significant_height_m:
        return out
    c = wave_components(spec, seed, forward_speed_m_s=forward_speed_m_s, gravity_m_s2=gravity_m_s2,
                        moment_per_slope_Nm=0.0)
    size = c["amplitude_m"] * c["w"] ** power * np.exp(-c["k"] * spec.waves_depth_m)
    heading = math.radians(spec.waves_heading_deg)
    out[:, 0] = math.cos(heading) * _sum_of_cosines(t, size, c["encounter"], c["phase"] + phase_shift)
    quarter = phase_shift + 0.5 * math.pi  # -sin(phi + shift): for the velocity, d(eta)/dt
    out[:, 2] = _sum_of_cosines(t, size, c["encounter"], c["phase"] + quarter)
    return out


@dataclass(frozen=True)
class WaterFrame:
    """The frame that moves with the water at the vehicle, sampled at the physics step boundaries t_i = i dt of an
    episode; world frame as :func:`orbital_velocity_sequence` (x forward, z up), metres and seconds.

    ``start_velocity`` (3,): the waves' orbital velocity at t = 0 (m/s, :func:`orbital_velocity_sequence`'s first
    sample); ``acceleration`` (steps, 3): held over step i, (v_(i+1) - v_i) / dt (m/s^2), v_i that sequence's samples:
    the time derivative of the flow met along the vehicle's path (the encounter frequency), so the frame's velocity,
    ``start_velocity`` + dt (a_0 + ... + a_(i-1)), is the orbital velocity at every step boundary (to rounding) and
    piecewise linear between; ``displacement`` (steps + 1, 3): how far the frame has moved since t = 0 at t_i (m),
    the trapezoid sum of the orbital velocity (exact for that piecewise-linear velocity). 48 bytes per physics step.

    Why: in the frame of a uniform flow of acceleration a the vehicle sees still water and gravity g - a
    (``tests/vehicle/test_prestero.py`` checks the identity on the numpy reference). Flown there, MuJoCo's weight
    and ``gravcomp`` buoyancy carry m (g - a) and rho V (g - a) (the Froude-Krylov force) and the joints' armature
    the added mass's reaction to the water's acceleration, all inside ``mj_step``; the earth-frame position is the
    model's plus ``displacement``, the earth-frame velocity the model's plus the frame's.
    """

    start_velocity: np.ndarray
    acceleration: np.ndarray
    displacement: np.ndarray


def water_frame(spec: DisturbanceSpec, seed: int, *, steps: int, dt: float, forward_speed_m_s: float,
                gravity_m_s2: float) -> WaterFrame:
    """The :class:`WaterFrame` of an episode of ``steps`` physics steps of ``dt`` s in the sea of ``spec`` (the
    components of :func:`orbital_velocity_sequence`: the same seed, spectrum and encounter frequency)."""
    v = orbital_velocity_sequence(spec, seed, steps=int(steps) + 1, dt=dt, forward_speed_m_s=forward_speed_m_s,
                                  gravity_m_s2=gravity_m_s2)
    acceleration = np.diff(v, axis=0) / float(dt)
    displacement = np.zeros_like(v)
    np.cumsum(0.5 * float(dt) * (v[:-1] + v[1:]), axis=0, out=displacement[1:])
    start = v[0].copy()
    for a in (start, acceleration, displacement):
        a.setflags(write=False)  # shared by every episode of a runner: read only
    return WaterFrame(start_velocity=start, acceleration=acceleration, displacement=displacement)
