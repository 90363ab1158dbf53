"""The MuJoCo REMUS 100 against the numpy reference: the linear model (mjd_transitionFD at the trim, continuous
time, plane angle in) against Prestero's state space with the realised terms in place (the model card's list),
and the same manoeuvres flown by both: a +-10 deg plane doublet and a 5 m depth change under one autopilot.

Tolerances. Linear: poles within 2 % of their magnitude (1e-3 1/s for the depth integrator), plane-to-pitch
and plane-to-depth within 2 % and 2 deg, 0.05-5 rad/s. Nonlinear, against the reference with the realised terms
(the card's list, including MuJoCo's lift law and the world-fixed slides): what is left is the body-lift
element's lift curve (sin(2a)/2 about -0.046 rad: -0.6 % of 1.9 N at 0.1 rad) and the integrators (MuJoCo's
semi-implicit 1 ms step against RK4 at 10 ms with the plane held per 10 ms: 1e-3 of the excursions here), grown
by the open-loop instability (e-folding 3.5 s) in the 6 s doublet: pitch and depth within 3 % of their
excursions, speed within 0.2 %; under the autopilot nothing grows: depth 0.5 %, pitch 2 %, plane 5 % (the
plane saturates, so small timing differences show at full amplitude), speed 0.2 %. Measured: doublet 1.3 % /
0.8 % / 0.03 %, depth change 0.07 % / 0.6 % / 2.5 % / 0.03 %. Against Prestero's published model the same
manoeuvres differ by 6.6 % / 10.9 % / 1.7 % and 2.4 % / 6.3 % / 7.2 % / 4.8 %: the card explains each term.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from auvmj.vehicle import prestero as P

from .conftest import DEPTH_CHANGE_TOLERANCE, DOUBLET_TOLERANCE, compare

W = np.logspace(math.log10(0.05), math.log10(5.0), 60)


def _poles_match(a, b, rel=0.02, near_zero=1e-3):
    a, b = np.sort_complex(a), np.sort_complex(b)
    return all(abs(x - y) <= max(rel * abs(y), near_zero if abs(y) < 0.05 else 0.0) for x, y in zip(a, b))


@pytest.fixture(scope="module")
def linear(remus, realised):
    A, B = remus.linear_model()
    Ar, Br = P.linearise(realised, P.trim(realised, 1.5))
    Ap, Bp = P.linearise(P.PRESTERO, P.trim(P.PRESTERO, 1.5))
    return (A, B), (Ar, Br), (Ap, Bp)


def test_poles_match_the_reference_with_realised_terms(linear):
    (A, _), (Ar, _), _ = linear
    assert _poles_match(np.linalg.eigvals(A), np.linalg.eigvals(Ar)), (np.linalg.eigvals(A), np.linalg.eigvals(Ar))


@pytest.mark.parametrize("output", ["pitch", "depth"])
def test_frequency_response_matches_the_reference(linear, output):
    (A, B), (Ar, Br), _ = linear
    n1, d1 = P.transfer_function(A, B, output)
    n2, d2 = P.transfer_function(Ar, Br, output)
    h1, h2 = signal.freqs(n1, d1, W)[1], signal.freqs(n2, d2, W)[1]
    assert np.max(abs(abs(h1) / abs(h2) - 1.0)) < 0.02
    assert np.max(abs(np.degrees(np.angle(h1 / h2)))) < 2.0


def test_the_published_model_differs_where_the_card_says(linear):
    """Reported, not matched: Prestero's own coefficients (lift along body z, hull-frame added mass at every
    pitch) put the unstable pair elsewhere; both are open-loop unstable, the fast pole agrees within 2 %."""
    (A, _), _, (Ap, _) = linear
    pm, pp = np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(np.linalg.eigvals(Ap))
    assert max(pm.real) > 0.2 and max(pp.real) > 0.2
    assert pm[0].real == pytest.approx(pp[0].real, rel=0.02)  # the fast heave-pitch pole
    assert not _poles_match(pm, pp)


def test_plane_to_pitch_tf_is_the_linear_model_s(remus, linear):
    (A, B), _, _ = linear
    num, den = remus.plane_to_pitch_tf()
    n2, d2 = P.transfer_function(A, B, "pitch")
    assert np.allclose(num, n2) and np.allclose(den, d2)
    assert len(den) == 6 and np.isclose(den[-1], 0.0, atol=1e-6)  # 5 states; the depth integrator's pole at 0


def test_doublet_matches_the_reference(doublet):
    err = compare(*doublet)  # the same plane angles (the servo's output in MuJoCo), about each model's own trim
    assert all(err[k] < tol for k, tol in DOUBLET_TOLERANCE.items()), err


def test_depth_change_matches_the_reference(depth_change):
    mj, ref = depth_change
    assert mj[-1, 4] - mj[0, 4] > 4.0  # it did go down about 5 m
    err = compare(mj, ref)
    assert all(err[k] < tol for k, tol in DEPTH_CHANGE_TOLERANCE.items()), err
