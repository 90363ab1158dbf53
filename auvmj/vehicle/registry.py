"""The vehicles a scenario can name, and how each becomes the model the physical loop runs.

- ``paper``: the identified pitch model G(s) read as a hull on a hinge, calibrated to the scenario's
  [plant] (:mod:`auvmj.vehicle.calibration`);
- ``remus100``: REMUS 100 in the vertical plane from Prestero's (2001) coefficients
  (:mod:`auvmj.vehicle.remus100`), trimmed at the scenario's cruise speed;
- a path to an MJCF file: a vehicle file of either kind, written by the testbed (``auvmj calibrate
  --out``, a REMUS model at another speed) or by a user, checked for what the loop needs.

Every model has what the loop reads: ``xml``, ``timestep``, ``mode``, ``plant`` (its own linear model
from the stern-plane angle to the pitch, for the stability check), ``vehicle`` (sizes for the log's
scene, the servo, the speed), ``deflection_limit_rad`` (the command range about the trim angle),
``params_dict()`` (what the log records) and :func:`max_holdable_pitch_rad`.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from auvmj.errors import InputError
from auvmj.plant import TransferPlant
from auvmj.vehicle.description import Servo

REMUS_DEFAULT_SPEED_M_S = 1.5  # Prestero's (2001) coefficients are for this speed


@dataclass(frozen=True)
class PlaneGeometry:
    """What the log's 3D scene draws and the loop reads of a vehicle other than the paper's (SI units)."""

    hull_length_m: float
    hull_diameter_m: float
    stern_plane_hinge_pos_m: tuple[float, float, float]
    stern_plane_half_size_m: tuple[float, float, float]
    servo: Servo
    forward_speed_m_s: float
    gravity_m_s2: float


@dataclass(frozen=True)
class _Restoring:
    restoring_nm_per_rad: float  # m g BG: the wave-slope moment's scale (N m/rad)


@dataclass(frozen=True)
class VehicleModel:
    """A vertical-plane vehicle ready for the loop (REMUS 100, or a file of that kind)."""

    name: str
    xml: str
    mode: str
    plant: TransferPlant
    vehicle: PlaneGeometry
    trim_pitch_rad: float
    trim_plane_rad: float
    trim_thrust_n: float
    params: _Restoring
    timestep: float
    source: str  # the committed file it equals, or how it was made (the log's auvmj.model path)
    waves_through_flow: bool = True  # waves reach it through the flow: flown in the water's frame (auvmj.sim.physics)

    @property
    def deflection_limit_rad(self) -> float:
        """The command range about the trim angle that keeps the plane inside its stop on both sides."""
        return self.vehicle.servo.deflection_limit_rad - abs(self.trim_plane_rad)

    def params_dict(self) -> dict[str, float | str]:
        return {"vehicle": self.name, "cruise_speed_m_s": self.vehicle.forward_speed_m_s,
                "trim_pitch_rad": self.trim_pitch_rad, "trim_plane_rad": self.trim_plane_rad,
                "trim_thrust_n": self.trim_thrust_n, "linear_model": str(self.plant)}

    def max_holdable_pitch_rad(self) -> float:
        """The largest pitch from trim held in steady state at the tighter plane stop (linear, |DC gain|)."""
        try:
            return abs(self.plant.dc_gain) * self.deflection_limit_rad
        except InputError:
            return math.inf


def _pitch_plant(a, b, description: str) -> TransferPlant:
    """Stern-plane angle -> pitch of the (u, w, q, theta) part of the vertical-plane model (depth, the last
    state, never feeds back: its pole at 0 would only cancel a zero)."""
    import numpy as np
    from scipy import signal

    a4, b4 = np.asarray(a)[:4, :4], np.asarray(b)[:4].reshape(4, 1)
    c = np.zeros((1, 4))
    c[0, 3] = 1.0
    num, den = signal.ss2tf(a4, b4, c, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-12 * np.max(np.abs(num[0])), 0.0, num[0]), "f")
    return TransferPlant(tuple(float(x) for x in num), tuple(float(x) for x in den), description)


@functools.lru_cache(maxsize=16)
def remus100_model(cruise_speed_m_s: float, mode: str, servo: Servo) -> VehicleModel:
    """REMUS 100 trimmed at ``cruise_speed_m_s`` behind ``servo`` (built once per speed, mode and servo)."""
    from auvmj.vehicle import remus100

    if mode != "realistic":
        raise InputError(f"vehicle 'remus100' flies behind its stern-plane servo: mode must be 'realistic', got {mode!r}")
    with warnings.catch_warnings():  # scipy's "not making good progress" from the builder's inner solves
        warnings.simplefilter("ignore", RuntimeWarning)
        r = remus100.build_remus100(cruise_speed_m_s)
    a, b = r.linear_model()
    c = r.design.coefficients
    geometry = PlaneGeometry(
        hull_length_m=c.length_m, hull_diameter_m=c.diameter_m,
        stern_plane_hinge_pos_m=(r.design.x_fin_m, 0.0, 0.0), stern_plane_half_size_m=(0.03, c.diameter_m / 2 + 0.0857, 0.004),
        servo=r.design.servo, forward_speed_m_s=cruise_speed_m_s, gravity_m_s2=c.gravity_m_s2,
    )
    plant = _pitch_plant(a, b, f"REMUS 100 at {cruise_speed_m_s:g} m/s, surge, heave and pitch (mjd_transitionFD)")
    committed = Path(__file__).resolve().parents[2] / "models" / "remus100" / "remus100.xml"
    try:
        source = "models/remus100/remus100.xml" if committed.read_text() == r.xml else None
    except OSError:
        source = None
    source = source or f"generated by auvmj.vehicle.remus100.build_remus100(cruise_speed_m_s={cruise_speed_m_s!r})"
    return VehicleModel(
        name="remus100", xml=r.xml, source=source, mode=mode, plant=plant, vehicle=geometry,
        trim_pitch_rad=r.trim.pitch_rad, trim_plane_rad=r.trim.plane_rad, trim_thrust_n=r.trim.thrust_n,
        params=_Restoring(restoring_nm_per_rad=c.weight_n * c.z_g_m), timestep=float(r.design.timestep_s),
    )



def vehicle_file_model(path: str, mode: str, cruise_speed_m_s: float | None = None):
    """The vehicle in the MJCF file ``path`` (:mod:`auvmj.vehicle.vehicle_file`, checked there, one line naming the
    file and what it lacks): a ``pitch_hinge`` file as a :class:`~auvmj.vehicle.calibration.CalibratedModel`
    (the batched engine steps it as it steps the paper's), a ``vertical_plane`` file as a :class:`VehicleModel`;
    each with the linear model of its own physics at its trim. ``mode`` must be the file's; a file is trimmed at
    its own speed, so ``cruise_speed_m_s`` must be None."""
    return _file_model(path, mode, cruise_speed_m_s)


@functools.lru_cache(maxsize=16)
def _cached_file_model(path: str, digest: str, mode: str):
    from auvmj.vehicle import vehicle_file as vf
    from auvmj.vehicle.calibration import CalibratedModel

    f = vf.read(path, mode)
    if f.kind == vf.HINGE_KIND:
        params, plant = vf.hinge_calibration(f)
        return CalibratedModel(xml=f.xml, params=params, plant=plant, vehicle=vf.hinge_vehicle(f), name=f.name,
                               source=path)
    from auvmj.vehicle.remus100 import linearise_model

    a, b = linearise_model(f.model)
    length, diameter = vf.hull_size(f)
    hinge_pos, plane_half = vf.plane_geometry(f)
    geometry = PlaneGeometry(hull_length_m=length, hull_diameter_m=diameter, stern_plane_hinge_pos_m=hinge_pos,
                             stern_plane_half_size_m=plane_half, servo=vf.servo(f),
                             forward_speed_m_s=f.cruise_speed_m_s, gravity_m_s2=-float(f.model.opt.gravity[2]))
    pitch, plane, thrust = vf.plane_trim(f)
    plant = _pitch_plant(a, b, f"{f.name} at {f.cruise_speed_m_s:g} m/s, surge, heave and pitch (mjd_transitionFD)")
    return VehicleModel(
        name=f.name, xml=f.xml, source=path, mode=mode, plant=plant, vehicle=geometry, trim_pitch_rad=pitch,
        trim_plane_rad=plane, trim_thrust_n=thrust, params=_Restoring(restoring_nm_per_rad=vf.restoring_nm_per_rad(f)),
        timestep=float(f.model.opt.timestep),
    )


def _file_model(path: str, mode: str, cruise_speed_m_s: float | None):
    import hashlib

    if cruise_speed_m_s is not None:
        raise InputError(f"vehicle {path!r}: cruise_speed_m_s = {cruise_speed_m_s!r}: a vehicle file is trimmed at "
                         "its own speed (its keyframe 'trim'); write the vehicle at another speed instead")
    try:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        digest = ""  # read (and refused in one line) by vehicle_file.read
    return _cached_file_model(path, digest, mode)  # built once per content: a changed file is read again




def file_design_plant(path: str):
    """The b / (s^2 + a1 s + a0) the tuning recipes design on for the vehicle file ``path`` (in its own mode): a
    hull on a hinge's own linear model; a vertical-plane vehicle pitching alone, with surge and heave held
    (:func:`auvmj.vehicle.vehicle_file.pitch_only_plant` of its own linearisation and mass matrix)."""
    from auvmj.inputs import mjcf_custom_text
    from auvmj.plant import PitchPlant

    model = vehicle_file_model(path, mjcf_custom_text(path, "auvmj_mode") or "realistic")
    if isinstance(model.plant, PitchPlant):
        return model.plant
    from auvmj.vehicle import vehicle_file as vf
    from auvmj.vehicle.remus100 import linearise_model

    f = vf.read(path, "realistic")
    return vf.pitch_only_plant(f, *linearise_model(f.model))
