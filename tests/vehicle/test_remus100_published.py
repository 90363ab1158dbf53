"""The MuJoCo REMUS 100 against Prestero's purely published equations (no term replaced by its realised value),
and the bound the realised terms' differences imply.

Which terms make the gap: the reference with all realised terms but one put back to Prestero's, against the
reference with all of them (the same two manoeuvres the dynamics tests fly). The MuJoCo run is within the
realised-term tolerance T of that reference (tests/vehicle/test_remus100_dynamics.py), and the published model
differs from it by the five terms together; to first order in the term differences their effects add, so

    |MuJoCo - published| <= T + sum_i |effect of term i|          (largest over the run, each quantity)

This is the bound the model card states. It exceeds the issue's 5 % (pitch, depth) and 2 % (speed) in both
manoeuvres: no choice of tolerance inside it could promise those. Measured (1.5 m/s): doublet pitch 10.9 % against
a bound of 34.7 %, depth 6.6 against 33.2 %, speed 1.7 against 3.5 %; depth change pitch 6.3 against 16.7 %, depth
2.4 against 6.8 %, plane 7.2 against 20.4 %, speed 4.8 against 10.0 %. The terms, largest first in the doublet:
MuJoCo's fin lift law, X_wq, the lift's direction, the world-fixed added mass; in the depth change the world-fixed
added mass, the lift's direction, X_wq. M_w|w| and Z_q|q| add at most 2.7 % (the doublet's depth).
"""

from __future__ import annotations

import pytest

from auvmj.vehicle import prestero as P
from auvmj.vehicle import remus100 as R

from .conftest import DEPTH_CHANGE_TOLERANCE, DOUBLET_TOLERANCE, compare, depth_change_reference, doublet_reference

ISSUE = {"pitch": 0.05, "depth": 0.05, "speed": 0.02}  # issue 17's nonlinear check


def put_back(remus, realised) -> dict:
    """The realised-term reference with one of the card's terms put back to Prestero's."""
    d = remus.design
    c = d.coefficients
    a1, xc = -c.X_udot, d.x_c_m
    return {
        "lift along body z": realised.with_terms(lift_normal_to_flow=0.0),
        # what the world-axis armature adds to X (-a1 w q, a1 x_c q^2) taken off, so the total is Prestero's
        "X_wq, X_qq": realised.with_terms(X_wq=c.X_wq + a1, X_qq=c.X_qq - a1 * xc),
        "hull-frame added mass": R.realised_terms(d, world_axes=False),
        "straight-line fin": realised.with_terms(fin_lift_law=0.0),
        "M_w|w|, Z_q|q|": realised.with_terms(M_ww=c.M_ww, Z_qq=c.Z_qq),
    }


@pytest.fixture(scope="module")
def gap(remus, realised, doublet, depth_change):
    mj_d, ref_d = doublet
    mj_c, ref_c = depth_change
    out = {}
    for name, runs, fly, tolerance in (
        ("doublet", (mj_d, ref_d), lambda c: doublet_reference(remus, c, mj_d), DOUBLET_TOLERANCE),
        ("depth change", (mj_c, ref_c), lambda c: depth_change_reference(remus, c), DEPTH_CHANGE_TOLERANCE),
    ):
        mj, ref = runs
        effects = {term: compare(fly(c), ref) for term, c in put_back(remus, realised).items()}
        bound = {k: tolerance.get(k, 0.0) + sum(e[k] for e in effects.values()) for k in tolerance}
        out[name] = {"published": compare(mj, fly(P.PRESTERO)), "effects": effects, "bound": bound}
    return out


@pytest.mark.parametrize("manoeuvre", ["doublet", "depth change"])
def test_the_published_model_is_within_the_bound_the_term_errors_imply(gap, manoeuvre):
    g = gap[manoeuvre]
    for k, bound in g["bound"].items():
        assert g["published"][k] <= bound, (k, g["published"][k], bound)


@pytest.mark.parametrize("manoeuvre", ["doublet", "depth change"])
def test_the_bound_is_beyond_the_issue_s_figures_and_the_gap_is_real(gap, manoeuvre):
    g = gap[manoeuvre]
    assert all(g["bound"][k] > ISSUE[k] for k in ISSUE), g["bound"]
    assert g["published"]["pitch"] > ISSUE["pitch"]  # the published model is not within 5 % in pitch
    # M_w|w| and Z_q|q| (not modelled) are not what makes it
    small = g["effects"]["M_w|w|, Z_q|q|"]
    assert max(small[k] for k in ISSUE) < 0.03 and max(small[k] for k in ISSUE) < 0.5 * g["published"]["pitch"]
