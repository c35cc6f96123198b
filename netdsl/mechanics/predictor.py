"""Extrapolation of the displacement along the growth or load path, for Newton's starting point.

The mechanics is quasi-static, so its converged states are a smooth function u(θ) of the growth
field. Given the last converged states (θ_k, u_k), k = oldest … current, a new θ is placed on the
path by its projection on the last increment, and u is extrapolated by Lagrange polynomials in
that path coordinate (linear from two states, quadratic from three): the starting error is
O(h²) or O(h³) in the step, against O(h) for the last state itself. During a pressure ramp
(θ fixed, the load raised) the same extrapolation runs along the load path, with the pressure
as the path coordinate (`path_weights`).
"""

from __future__ import annotations

import numpy as np


def extrapolation_weights(thetas: list[np.ndarray], theta_new: np.ndarray,
                          max_step: float = 4.0, dot=np.dot) -> list[float] | None:
    """Weights w_k with u(θ_new) ≈ Σ w_k u_k for the states θ_k of `thetas` (oldest first, the
    last one current; [nv] arrays, 2 or 3 of them), or None when θ_new does not continue the
    path forward (projection s on the last increment outside (0, max_step]). With three states
    whose earlier increment does not point forward on the last one, the linear weights of the
    last two. `dot(a, b)` is the inner product (a collective sum over ranks under MPI)."""
    if len(thetas) < 2:
        return None
    d_last = thetas[-1] - thetas[-2]
    den = float(dot(d_last, d_last))
    if not den > 0:
        return None
    s = float(dot(theta_new - thetas[-1], d_last)) / den
    if not 0.0 < s <= max_step:
        return None
    nodes = [-1.0, 0.0]                                  # path coordinate, unit = last increment
    if len(thetas) >= 3:
        q = float(dot(thetas[-2] - thetas[-3], d_last)) / den
        if 0.0 < q <= max_step:
            nodes = [-1.0 - q] + nodes
    weights = []
    for i, xi in enumerate(nodes):
        w = 1.0
        for j, xj in enumerate(nodes):
            if j != i:
                w *= (s - xj) / (xi - xj)
        weights.append(w)
    return [0.0] * (len(thetas) - len(nodes)) + weights


def candidate_weights(thetas: list[np.ndarray], theta_new: np.ndarray, max_step: float = 4.0,
                      dot=np.dot) -> list[list[float]]:
    """The weight lists of `extrapolation_weights` worth trying, in order, each aligned with
    `thetas` (oldest first, the last current; any number): quadratic through the last three
    states when that is defined, then linear through the last two; none when θ_new does not
    continue the path forward. The same list is never given twice."""
    out: list[list[float]] = []
    for depth in (3, 2):
        if len(thetas) < depth:
            continue
        w = extrapolation_weights(thetas[-depth:], theta_new, max_step, dot)
        if w is None:
            break
        w = [0.0] * (len(thetas) - depth) + w
        if w not in out:
            out.append(w)
    return out


def path_weights(states: list[tuple[np.ndarray, float]], theta_new: np.ndarray,
                 pressure_new: float, dot=np.dot) -> tuple[int, list[list[float]]]:
    """Extrapolation weights for u at (θ_new, pressure_new) from converged states (θ_k,
    pressure_k), oldest first, the last current: along the growth path through the last states
    at this pressure (`candidate_weights`), or, when the pressure changes at a fixed θ (the load
    ramp), along the load path through the last states at this θ, the pressure as the path
    coordinate. Returns (first, weight lists aligned with states[first:]); no lists when neither
    path continues. `dot` is the global inner product of θ arrays (collective under MPI)."""
    def same(a, b) -> bool:
        d = a - b
        return float(dot(d, d)) == 0.0

    first = len(states) - 1
    if states[-1][1] == pressure_new:
        while first > 0 and states[first - 1][1] == pressure_new:
            first -= 1
        return first, candidate_weights([st[0] for st in states[first:]], theta_new,
                                        dot=dot)
    if not same(states[-1][0], theta_new):
        return first, []
    while first > 0 and same(states[first - 1][0], theta_new):
        first -= 1
    loads = [np.array([st[1]], float) for st in states[first:]]
    return first, candidate_weights(loads, np.array([pressure_new], float))


def advance_history(past: list[tuple], current: tuple, new: tuple, revision: bool = False,
                    keep: int = 2) -> list[tuple]:
    """The states before `new` once it has converged: `past` (oldest first) with `current`
    appended (the last `keep`), or `past` unchanged when `new` is a `revision` of `current`
    at the same pressure: the caller re-solved the step that gave `current` with corrected
    inputs (a two-way step's repeat), so `new` replaces it. Kept, such a near-duplicate would
    become the path's last increment and the next extrapolation would project a whole step
    onto it (s far beyond `max_step`: no predictor). The caller says so because the states
    cannot: a small step after a rejected one looks like a revision (θ close to the current
    one), and treating it as one froze the path's last state for the rest of a run (graft
    case 4: every later step was projected on a growing old increment, s ≈ 0.03-0.18, and the
    predictor removed a third of the starting residual instead of most of it). States are
    tuples (θ [nv], pressure, ...)."""
    if revision and past and past[-1][1] == current[1] == new[1]:
        return past
    return (past + [current])[-keep:]
