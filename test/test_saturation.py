# SPDX-License-Identifier: Apache-2.0
"""The smooth saturation F_{a,b} of the Notations section (used in eq. 11) and the Proposition 3 property."""

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vtolft_ros.core.saturation import smooth_saturation as F
from vtolft_ros.core.saturation import smooth_saturation_derivative as dF

SET = settings(max_examples=200, deadline=None)

a_s = st.floats(0.01, 10.0)
b_s = st.floats(0.01, 5.0)
x_s = st.floats(-100.0, 100.0, allow_nan=False)


@SET
@given(x_s, a_s, b_s)
def test_odd(x, a, b):
    assert F(-x, a, b) == -F(x, a, b)
    assert dF(-x, a, b) == dF(x, a, b)


@SET
@given(st.floats(-1.0, 1.0), a_s, b_s)
def test_identity_on_linear_range(frac, a, b):
    x = frac * a
    assert F(x, a, b) == x
    assert dF(x, a, b) == 1.0


@SET
@given(x_s, a_s, b_s)
def test_bounded_by_a_plus_b(x, a, b):
    y = F(x, a, b)
    assert abs(y) <= a + b
    # strictly inside wherever exp(-(|x|-a)/b) is representable against a + b
    if abs(x) - a < 20 * b:
        assert abs(y) < a + b
    # never larger in magnitude than the input, same sign
    assert abs(y) <= abs(x) + 1e-15
    assert y * x >= 0


@SET
@given(x_s, x_s, a_s, b_s)
def test_monotone_increasing(x1, x2, a, b):
    lo, hi = min(x1, x2), max(x1, x2)
    assert F(lo, a, b) <= F(hi, a, b)
    if hi > lo and max(abs(lo), abs(hi)) - a < 20 * b and hi - lo > 1e-9 * (1 + abs(hi)):
        assert F(lo, a, b) < F(hi, a, b)


@pytest.mark.parametrize("a,b", [(1.0, 0.1), (4.0, 0.1), (5.0, 0.1), (0.5, 2.0), (0.01, 0.01)])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_continuous_and_c1_at_the_corners(a, b, sign):
    c = sign * a
    assert F(c, a, b) == c
    # continuity: one-sided limits of F at +-a
    for h in (1e-3, 1e-5, 1e-7):
        assert F(c + h, a, b) == pytest.approx(c + h, abs=h * h / b + 1e-15)
        assert F(c - h, a, b) == pytest.approx(c - h, abs=h * h / b + 1e-15)
    # C1: one-sided difference quotients both tend to 1, with error O(h / b) from the outside branch
    for h in (1e-3, 1e-4, 1e-5):
        right = (F(c + h, a, b) - F(c, a, b)) / h
        left = (F(c, a, b) - F(c - h, a, b)) / h
        assert right == pytest.approx(1.0, abs=h / b + 1e-8)
        assert left == pytest.approx(1.0, abs=h / b + 1e-8)
        # and the derivative function is continuous there
        assert dF(c + h, a, b) == pytest.approx(1.0, abs=h / b + 1e-12)
        assert dF(c - h, a, b) == pytest.approx(1.0, abs=h / b + 1e-12)


@SET
@given(st.floats(-30.0, 30.0), a_s, st.floats(0.05, 5.0))
def test_derivative_matches_central_finite_difference(x, a, b):
    h = 1e-6 * b
    fd = (F(x + h, a, b) - F(x - h, a, b)) / (2 * h)
    # F'' is bounded by 1/b (and jumps at the corners), so the central difference error is <= h/b
    assert dF(x, a, b) == pytest.approx(fd, abs=2 * h / b + 1e-7)


@SET
@given(st.floats(0.0, 50.0), a_s, b_s)
def test_outside_branch_approaches_a_plus_b_exponentially(dx, a, b):
    y = F(a + dx, a, b)
    assert (a + b) - y == pytest.approx(b * math.exp(-dx / b), rel=1e-9, abs=1e-12)


@SET
@given(x_s, st.floats(-1.0, 1.0), a_s, b_s)
def test_proposition3_saturation_never_increases_the_estimation_error(x, frac, a, b):
    """For any true value u with |u| <= a (the saturation's linear range): |F(x) - u| <= |x - u|."""
    u = frac * a
    assert abs(F(x, a, b) - u) <= abs(x - u) + 1e-12


@SET
@given(st.floats(0.0, 100.0), a_s, b_s)
def test_proposition3_eq35_x_minus_F_is_increasing_outside(dx, a, b):
    """y(x) = x - F(x) has y' = 1 - e^{-(x-a)/b} > 0 for x > a (eq. 35), so x > F(x) > a there."""
    assume(dx > 1e-9)
    x = a + dx
    y = F(x, a, b)
    assert a < y <= x
    if dx * dx / (2 * b) > 1e-12 * (1 + x):   # x - F(x) ~ dx^2 / (2 b) is representable
        assert y < x
    assert 1.0 - dF(x, a, b) == pytest.approx(1.0 - math.exp(-dx / b), abs=1e-12)
    assert 1.0 - dF(x, a, b) >= 0.0
