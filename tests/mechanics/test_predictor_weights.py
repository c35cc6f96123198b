"""netdsl.mechanics.predictor: Lagrange extrapolation along the growth path is exact for
displacements polynomial in the path coordinate, and declines paths that do not go forward."""

import numpy as np
import pytest

from netdsl.mechanics.predictor import extrapolation_weights

rng = np.random.default_rng(5)
G = rng.random(50)                       # a growth pattern
U0, U1, U2 = (rng.standard_normal(30) for _ in range(3))


def theta(f):
    return 1.0 + f * G                   # separable growth: the path coordinate is f


def u(f, degree):
    return U0 + f * U1 + (f * f * U2 if degree == 2 else 0.0)


@pytest.mark.parametrize("fs, degree", [((0.1, 0.25, 0.32), 2), ((0.25, 0.32), 1),
                                        ((0.15, 0.3, 0.35), 2)])
def test_exact_for_polynomial_paths(fs, degree):
    f_new = fs[-1] + 0.11
    w = extrapolation_weights([theta(f) for f in fs], theta(f_new))
    assert w is not None and abs(sum(w) - 1.0) < 1e-12
    predicted = sum(wk * u(f, degree) for wk, f in zip(w, fs))
    np.testing.assert_allclose(predicted, u(f_new, degree), rtol=0, atol=1e-12)


def test_quadratic_beats_linear_on_a_curved_path():
    fs, f_new = (0.1, 0.2, 0.3), 0.4
    exact = u(f_new, 2)
    errors = []
    for depth in (3, 2):
        w = extrapolation_weights([theta(f) for f in fs[-depth:]], theta(f_new))
        errors.append(np.abs(sum(wk * u(f, 2) for wk, f in zip(w, fs[-depth:])) - exact).max())
    assert errors[0] < 1e-12 < errors[1]


def test_no_prediction_backwards_or_standing_still():
    thetas = [theta(0.1), theta(0.2)]
    assert extrapolation_weights(thetas, theta(0.15)) is None        # reversing growth
    assert extrapolation_weights(thetas, theta(0.2)) is None         # no change
    assert extrapolation_weights([theta(0.2), theta(0.2)], theta(0.3)) is None
    assert extrapolation_weights(thetas[:1], theta(0.3)) is None


def test_an_earlier_backward_increment_falls_back_to_two_states():
    w = extrapolation_weights([theta(0.3), theta(0.1), theta(0.2)], theta(0.3))
    assert w[0] == 0.0 and w[1:] == pytest.approx([-1.0, 2.0])


def test_candidates_quadratic_then_linear_never_the_same_twice():
    from netdsl.mechanics.predictor import candidate_weights
    thetas = [theta(f) for f in (0.1, 0.2, 0.3)]
    quad, lin = candidate_weights(thetas, theta(0.4))
    assert quad == extrapolation_weights(thetas, theta(0.4))
    assert lin[0] == 0.0 and lin[1:] == pytest.approx([-1.0, 2.0])
    # the earlier increment goes backward: the three-state weights are the linear ones, once
    assert len(candidate_weights([theta(0.3), theta(0.1), theta(0.2)], theta(0.3))) == 1
    assert candidate_weights(thetas, theta(0.25)) == []            # growth reversing
    assert candidate_weights(thetas[:1], theta(0.4)) == []


def test_path_weights_follow_the_growth_path_or_the_load_ramp():
    """At a fixed pressure the growth path (states at that pressure only); a pressure change at
    a fixed θ is the load ramp, extrapolated in the pressure (states at that θ only); a change
    of both continues neither path."""
    from netdsl.mechanics.predictor import path_weights

    one, grown = np.ones(4), np.full(4, 1.2)
    ramp = [(one, 0.0), (one, 0.1), (one, 0.2)]
    first, weights = path_weights(ramp, one, 0.3)
    assert first == 0 and np.allclose(weights[0], [1.0, -3.0, 3.0])     # quadratic, equal steps
    assert np.allclose(weights[1], [0.0, -1.0, 2.0])                     # then linear
    first, weights = path_weights(ramp, one, 0.25)
    assert np.allclose(weights[0], [0.375, -1.25, 1.875])                # half a step
    # growth after the ramp: only the last state is at this pressure, nothing to extrapolate
    assert path_weights(ramp, grown, 0.2) == (2, [])
    growth = ramp + [(np.full(4, 1.1), 0.2)]
    first, weights = path_weights(growth, grown, 0.2)
    assert first == 2 and np.allclose(weights[0], [-1.0, 2.0])
    assert path_weights(growth, np.full(4, 1.3), 0.3)[1] == []


def test_a_revised_state_replaces_the_current_one():
    """advance_history: a re-solve of the current state (`revision`, a two-way step's repeat)
    leaves the past states as they are, so the path's last increment stays a whole step; a
    state that continues the path is appended, however small its step (a step after a
    rejected one: taken for a revision, it froze the path's last state for the rest of a
    run)."""
    from netdsl.mechanics.predictor import advance_history

    past = [(theta(0.1), 0.0, "u0.1")]
    current = (theta(0.2), 0.0, "u0.2")
    revised = (theta(0.2) + 0.01 * G * G, 0.0)

    def labels(states):
        return [st[2] for st in states]

    assert labels(advance_history(past, current, revised, revision=True)) == ["u0.1"]
    assert labels(advance_history(past, current, revised)) == ["u0.1", "u0.2"]
    assert labels(advance_history(past, current, (theta(0.3), 0.0))) == ["u0.1", "u0.2"]
    assert labels(advance_history([past[0], current], (theta(0.3), 0.0, "u0.3"),
                                  (theta(0.4), 0.0))) == ["u0.2", "u0.3"]
    # a small step after a large one continues the path, and so does the next one
    small = (theta(0.21), 0.0, "u0.21")
    history = advance_history(past, current, small[:2])
    assert labels(advance_history(history, small, (theta(0.22), 0.0))) == ["u0.2", "u0.21"]
    # a change of pressure (the load ramp) and the first state always continue the path
    assert labels(advance_history(past, current, (theta(0.2), 0.1), revision=True)) == \
        ["u0.1", "u0.2"]
    assert labels(advance_history([], current, revised, revision=True)) == ["u0.2"]