"""Step-size control of the adaptive extrapolation integrators (dense, sparse, with
sensitivities): one controller, njit so that the numba drivers inline it."""

from numba import njit

_INLINE = dict(cache=True, error_model="numpy", inline="always")

#: a rejected step below this fraction of max(|t|, span) ends the integration
UNDERFLOW = 1e-14


@njit(**_INLINE)
def step_factor(err, order):
    """Factor of the next step size: the standard controller limited to [0.2, 4]; 0.25 when
    the error is not a number."""
    if err == err:
        return min(4.0, max(0.2, 0.9 * max(err, 1e-10) ** (-1.0 / order)))
    return 0.25


@njit(**_INLINE)
def after_rejection(H, fac, t, span):
    """The step size to retry with after a rejected step of length H; 0 when it underflows."""
    h = H * min(fac, 0.5)
    return 0.0 if h <= UNDERFLOW * max(abs(t), span) else h


@njit(**_INLINE)
def after_acceptance(H, h, fac, last):
    """The next step size after an accepted step of length H (h the planned one; ``last``:
    the step was cut to end on an output time, so a shorter H does not shrink h)."""
    if last and H < h:
        return max(h, H * fac)
    return H * fac
