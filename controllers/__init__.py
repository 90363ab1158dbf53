"""The five pitch controllers of Hassaan (2025), each with the paper's gains as its defaults, and the
ways to bring your own.

``REGISTRY`` maps the built-in ids used everywhere (CLI, JSON, logs) to their classes, in the
paper's order; :func:`make` builds a controller from any reference (a built-in id, ``tf``,
``package.module:Class`` or ``path/to/file.py:Class``, see :mod:`controllers.resolve`) with optional
gain overrides. A user's linear controller subclasses :class:`Controller` (or
:class:`UnityFeedbackController`); a Python law subclasses :class:`PythonController`.
"""

from __future__ import annotations

from controllers.base import Controller, StateSpace, TwoDof, UnityFeedbackController
from controllers.i_first_order import IFirstOrder
from controllers.i_pd import IPD
from controllers.i_second_order import ISecondOrder
from controllers.law import Observation, PythonController, is_python_law
from controllers.pd import PD
from controllers.pd_i import PDI
from controllers.transfer_function import TransferFunction

REGISTRY: dict[str, type[Controller]] = {
    cls.id: cls for cls in (PDI, IPD, IFirstOrder, ISecondOrder, PD)
}
CONTROLLER_IDS: tuple[str, ...] = tuple(REGISTRY)


def make(controller_id: str, **params: float) -> Controller:
    """The controller ``controller_id`` names (a built-in id with the paper's gains, or any reference
    of :mod:`controllers.resolve`), its defaults overridden by ``params``."""
    if controller_id in REGISTRY:
        return REGISTRY[controller_id]().replace(**params)
    from controllers import resolve

    return resolve.make(controller_id, params)


__all__ = [
    "CONTROLLER_IDS",
    "IFirstOrder",
    "IPD",
    "Observation",
    "PythonController",
    "TransferFunction",
    "UnityFeedbackController",
    "is_python_law",
    "ISecondOrder",
    "PD",
    "PDI",
    "REGISTRY",
    "Controller",
    "StateSpace",
    "TwoDof",
    "make",
]
