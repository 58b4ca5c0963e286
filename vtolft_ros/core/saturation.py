# SPDX-License-Identifier: Apache-2.0
"""The paper's smooth saturation F_{a,b} (Notations, used in eq. 11)."""

from math import exp


def smooth_saturation(x, a, b):
    """F_{a,b}(x): identity on [-a, a], exponential approach to +-(a + b) outside.

    F(x) = a + b (1 - exp(-(x - a)/b))  for x > a;  x on [-a, a];  -a - b (1 - exp((x + a)/b)) for x < -a.
    Continuous with continuous first derivative at +-a; odd; |F(x)| < a + b.
    """
    if x > a:
        return a + b * (1.0 - exp(-(x - a) / b))
    return -a - b * (1.0 - exp((x + a) / b)) if x < -a else x


def smooth_saturation_derivative(x, a, b):
    """dF_{a,b}/dx: 1 on [-a, a], exp(-(|x| - a)/b) outside."""
    if x > a:
        return exp(-(x - a) / b)
    return exp((x + a) / b) if x < -a else 1.0
