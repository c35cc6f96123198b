"""Anderson acceleration (netdsl.driver.acceleration): converges where plain iteration
diverges, and with weights of zero leaves components out of the least squares."""

import numpy as np
import pytest

from netdsl.driver.acceleration import Anderson


def _affine(n=6, radius=1.6, seed=3):
    """g(x) = A x + b with a spectral radius above 1 (plain iteration diverges) and the fixed
    point x* = (I − A)⁻¹ b."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.linspace(-radius, 0.5, n)
    A = Q @ np.diag(eig) @ Q.T
    b = rng.standard_normal(n)
    return (lambda x: A @ x + b), np.linalg.solve(np.eye(n) - A, b)


def test_plain_iteration_diverges_and_anderson_converges():
    g, star = _affine()
    x = np.zeros_like(star)
    for _ in range(8):
        x = g(x)
    assert np.linalg.norm(x - star) > 10 * np.linalg.norm(star)      # the map is expanding
    acc, x = Anderson(memory=6), np.zeros_like(star)
    for _ in range(8):                     # n + 2 images: a Krylov method ends in n + 1
        x = acc.next(x, g(x), np.ones_like(x))
    assert np.linalg.norm(x - star) < 1e-8 * np.linalg.norm(star)


def test_first_iterate_is_the_image_and_one_secant_solves_a_scalar_loop():
    acc = Anderson(memory=1)
    g = lambda x: -2.0 * x + 3.0                                        # noqa: E731, x* = 1
    x1 = acc.next(np.array([0.0]), g(np.array([0.0])), np.ones(1))
    assert x1 == pytest.approx([3.0])                                   # plain at first
    x2 = acc.next(x1, g(x1), np.ones(1))
    assert x2 == pytest.approx([1.0], abs=1e-14)                        # the secant is exact


def test_zero_weights_leave_components_out():
    """γ comes from the weighted components only: with the second (a far larger, different
    loop) weighted 0 the first is solved by one secant; weighted 1 it is not."""
    g = lambda x: np.array([-2.0 * x[0] + 3.0, 100.0 * x[1] + 5.0])     # noqa: E731

    def second_iterate(w):
        acc, x = Anderson(memory=2), np.zeros(2)
        for _ in range(2):
            x = acc.next(x, g(x), np.asarray(w, float))
        return x

    assert second_iterate([1.0, 0.0])[0] == pytest.approx(1.0, abs=1e-14)
    assert abs(second_iterate([1.0, 1.0])[0] - 1.0) > 0.1


def test_memory_must_be_positive():
    with pytest.raises(ValueError, match="memory"):
        Anderson(memory=0)


@pytest.mark.parametrize("relaxation", [1.0, 0.5, 0.2])
def test_gain_along_the_first_residual_is_measured_at_any_relaxation(relaxation):
    """g(x) = x* + G (x − x*), G = −2.9 (plain repeats grow the error 2.9× each): the gain
    read from the first two residuals is G whatever ω the first iterate took."""
    G, star = -2.9, np.array([1.0, -2.0, 0.5])
    acc, x0 = Anderson(memory=1, relaxation=relaxation), np.zeros(3)
    x1 = acc.next(x0, star + G * (x0 - star), np.ones(3))
    assert np.allclose(x1, x0 + relaxation * (1 - G) * (star - x0))
    assert acc.gain(np.ones(3)) is None                     # one residual: no gain yet
    x = acc.next(x1, star + G * (x1 - star), np.ones(3))
    assert acc.gain(np.ones(3)) == pytest.approx(G, rel=1e-12)
    for _ in range(4):                      # later residuals (past the memory) do not count
        x = acc.next(x, star + 0.5 * G * (x - star) + 0.1, np.ones(3))
    assert acc.gain(np.ones(3)) == pytest.approx(G, rel=1e-12)


def test_a_first_iterate_relaxed_by_one_over_one_minus_the_gain_is_the_fixed_point():
    G, star = -2.9, np.array([0.3, 4.0])
    acc, x0 = Anderson(memory=3, relaxation=1.0 / (1.0 - G)), np.array([2.0, -1.0])
    assert np.allclose(acc.next(x0, star + G * (x0 - star), np.ones(2)), star)


def test_aitken_finds_the_fixed_point_of_an_affine_map_where_picard_diverges():
    """g(x) = -1.5 x + 2.5 (fixed point 1, gain -1.5): from x = 0 the first iterate is g(0) =
    2.5, the second relaxed by ω = -ω ⟨r0, Δr⟩/‖Δr‖² = 15.625/39.0625 = 0.4 = 1/(1 - gain),
    which lands on the fixed point; Picard's residual grows by 1.5 per iteration."""
    from netdsl.driver.acceleration import Aitken, relative_change

    g = lambda x: -1.5 * x + 2.5  # noqa: E731
    aitken, x = Aitken(), np.zeros(3)
    x = aitken.next(x, g(x))
    np.testing.assert_allclose(x, 2.5, rtol=1e-15)
    x = aitken.next(x, g(x))
    assert aitken.omega == pytest.approx(0.4, rel=1e-14)
    np.testing.assert_allclose(x, 1.0, rtol=1e-14)
    assert relative_change(x, g(x)) < 1e-14
    picard, y = Aitken(adaptive=False), np.zeros(3)
    for _ in range(5):
        y = picard.next(y, g(y))
    assert picard.omega == 1.0
    np.testing.assert_allclose(np.abs(g(y) - y), 2.5 * 1.5 ** 5, rtol=1e-14)
