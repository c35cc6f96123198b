"""The noise models against PEtab's own formula, and their derivatives against central
differences."""

import numpy as np
import pytest
from petab.v1.calculate import calculate_single_llh

from netdsl.calibration.likelihood import DISTRIBUTIONS, TRANSFORMATIONS, terms
from netdsl.calibration.scales import SCALES, linear_derivative, to_linear, to_scale

Y = np.array([0.7, 1.3, 2.9, 0.05])
M = np.array([0.9, 1.1, 3.4, 0.08])
S = np.array([0.2, 0.5, 0.3, 1.7])


@pytest.mark.parametrize("transformation", TRANSFORMATIONS)
@pytest.mark.parametrize("distribution", DISTRIBUTIONS)
def test_terms_match_petab_and_central_differences(transformation, distribution):
    t = terms(Y, M, S, transformation, distribution)
    expected = [-calculate_single_llh(m, y, transformation, distribution, s)
                for y, m, s in zip(Y, M, S)]
    np.testing.assert_allclose(t.nllh, expected, rtol=1e-13)
    h = 1e-6
    dy = (terms(Y + h, M, S, transformation, distribution).nllh
          - terms(Y - h, M, S, transformation, distribution).nllh) / (2 * h)
    ds = (terms(Y, M, S + h, transformation, distribution).nllh
          - terms(Y, M, S - h, transformation, distribution).nllh) / (2 * h)
    np.testing.assert_allclose(t.d_simulation, dy, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(t.d_sigma, ds, rtol=1e-7, atol=1e-8)


def test_scales_round_trip_and_derivative():
    scales = SCALES
    v = np.array([0.3, 2.5, 40.0])
    x = to_scale(v, scales)
    np.testing.assert_allclose(x, [0.3, np.log(2.5), np.log10(40.0)])
    np.testing.assert_allclose(to_linear(x, scales), v, rtol=1e-15)
    h = 1e-7
    fd = (to_linear(x + h, scales) - to_linear(x - h, scales)) / (2 * h)
    np.testing.assert_allclose(linear_derivative(x, scales), fd, rtol=1e-7)
