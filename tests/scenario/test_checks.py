"""auvmj.scenario.checks: the pitch and the depth reference checks are one check with two ranges and units."""

from __future__ import annotations

import re

import pytest

from auvmj.scenario import checks as C

# (value check, non-zero check, list check, limit, the limit itself allowed, message)
QUANTITIES = [
    (C.pitch_angle, C.nonzero_pitch_angle, C.angles_list, 90.0, False, "must be a pitch angle with |value| < 90 deg"),
    (C.depth_change, C.nonzero_depth_change, C.depth_list, 100.0, True, "must be within +-100 m of the trim depth"),
]


@pytest.mark.parametrize(("value", "nonzero", "values", "limit", "inclusive", "message"), QUANTITIES)
def test_each_quantity_bounds_its_values_lists_and_steps(value, nonzero, values, limit, inclusive, message):
    inside = limit * (1 - 1e-12)
    assert value(inside) == inside and value(-inside) == -inside and value(3) == 3.0
    for bad in (limit * (1 + 1e-12), -limit * (1 + 1e-12), *(() if inclusive else (limit, -limit))):
        with pytest.raises(C.Invalid, match=re.escape(message)):
            value(bad)
    if inclusive:
        assert value(limit) == limit and value(-limit) == -limit
    for bad, what in ((float("nan"), "finite"), ("1", "a number"), (True, "a number")):
        with pytest.raises(C.Invalid, match=what):
            value(bad)
    with pytest.raises(C.Invalid, match="non-zero"):
        nonzero(0.0)
    assert nonzero(-1.5) == -1.5
    assert values([0.0, 1, -2.5]) == (0.0, 1.0, -2.5)
    for bad in ([], (1.0,), 1.0):
        with pytest.raises(C.Invalid, match="non-empty list of"):
            values(bad)
    with pytest.raises(C.Invalid, match=re.escape(message)):
        values([0.0, 2 * limit])
