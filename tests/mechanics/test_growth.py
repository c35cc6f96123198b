"""The band-pass growth law and its explicit/implicit updates (docs/theory.md §3)."""

import numpy as np

from netdsl.mechanics.growth import GrowthLaw


def test_band_pass_is_one_inside_and_vanishes_outside():
    law = GrowthLaw("C")
    k = law.k(np.array([1.0, 2.0, -2.0, 4.5, -4.5]))
    S = lambda x: 1 / (1 + np.exp(-x))  # noqa: E731
    assert np.isclose(k[0], S(4 / 0.3) - S(-2 / 0.3), rtol=1e-14) and k[0] > 0.998
    assert np.isclose(k[1], k[2]) and np.isclose(k[1], S(5 / 0.3) - S(-1 / 0.3))
    assert np.all(k[3:] < 0.01)


def test_derivative_matches_finite_differences():
    law = GrowthLaw("C")
    th = np.linspace(-4, 4, 17)
    h = 1e-6
    assert np.allclose(law.dk(th), (law.k(th + h) - law.k(th - h)) / (2 * h), atol=1e-6)


def test_theta_follows_one_plus_gain_times_concentration_change():
    law = GrowthLaw("C", gain=2.0)
    theta = np.ones(1)
    c = np.linspace(0, 0.25, 51)
    for c0, c1 in zip(c[:-1], c[1:]):
        theta = law.advance(theta, np.array([c1 - c0]))
    # k drops from 0.9987 at theta = 1 to 0.993 at theta = 1.5: within 0.5% of the growth
    assert abs(theta[0] - (1 + 2.0 * 0.25)) < 0.005 * 0.5


def test_implicit_update_solves_its_equation():
    law = GrowthLaw("C", update="implicit")
    theta0, dc = np.array([2.9, 1.0]), np.array([0.3, -0.2])
    theta1 = law.advance(theta0, dc)
    assert np.allclose(theta1, theta0 + law.k(theta1) * dc, atol=1e-12)


def test_both_laws_share_the_update_rules_of_the_protocol():
    """The band-pass law integrates over s = g c (span g Δc, rate k), a scene's law over t
    (span Δt, rate f): the implicit rule solves theta1 = theta0 + span rate(theta1) for both,
    the trapezoidal rule is the band-pass law's only."""
    import pytest

    from netdsl.errors import SolverError
    from netdsl.mechanics.growth import Drive, expression_growth_law

    band = GrowthLaw("C", gain=2.0, update="implicit")
    theta0, dc = np.array([1.0, 2.5]), np.array([0.1, -0.05])
    theta1 = band.advance(theta0, dc)
    np.testing.assert_allclose(theta1, theta0 + 2.0 * dc * band.k(theta1), atol=1e-13)
    drive = Drive.over_step(theta0, dc)
    np.testing.assert_allclose(band.span(drive), 2.0 * dc, rtol=1e-15)
    assert not band.reads_mechanics and band.second_order
    law = expression_growth_law({"law": "-(theta - 2)*J", "species": "C", "update": "implicit"},
                                ["C"])
    J = np.array([1.0, 3.0])
    theta1 = law.advance(theta0, dc, dt=0.5, fields={"J": J})
    np.testing.assert_allclose(theta1, (theta0 + 0.5 * 2 * J) / (1 + 0.5 * J), rtol=1e-14)
    assert law.reads_mechanics and not law.second_order
    with pytest.raises(SolverError, match="time.scheme = 'euler'"):
        law.advance(theta0, dc, dt=0.5, rule="trapezoidal")
