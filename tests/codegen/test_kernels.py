"""Generated kernels against central finite differences and known values."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from netdsl.codegen import compile_system
from netdsl.errors import NetdslError
from netdsl.network.functions import Hill, hill_value
from netdsl.network.odesystem import OdeSystem

H_REL = 1e-5
SMALL = st.floats(1e-7, 1e-3)
UNIT = st.floats(1e-7, 1.0)
N_VALUES = st.sampled_from([0.5, 1.0, 1.2, 4.0, 8.0])


def central(fun, x: np.ndarray, terms=0.0) -> tuple[np.ndarray, np.ndarray]:
    """d fun / d x by central differences with relative steps, and each entry's rounding noise:
    that of the values and of `terms`, a bound on the size of the terms each output sums (a
    rate that cancels to nearly zero still carries its terms' rounding)."""
    cols, noise = [], []
    for k in range(x.size):
        h = H_REL * abs(x[k]) if abs(x[k]) > 1e-9 else 1e-8
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        fp, fm = fun(xp), fun(xm)
        cols.append((fp - fm) / (2 * h))
        noise.append(50 * np.finfo(float).eps * (np.abs(fp) + np.abs(fm) + 2 * terms) / (2 * h))
    return np.stack(cols, axis=-1), np.stack(noise, axis=-1)


def assert_matches_fd(analytic, fd_and_noise):
    fd, noise = fd_and_noise
    scale = max(1.0, np.abs(analytic).max())
    bad = np.abs(analytic - fd) > 2e-5 * np.abs(fd) + 1e-9 * scale + noise
    assert not bad.any(), f"analytic\n{analytic}\nfinite differences\n{fd}"


def check_all_derivatives(cs, c, f, p):
    c2, f2 = c[None], f[None]
    J = cs.jacobian(c2, f2, p)[0]
    # the terms of rate i are at most about Σ_k |∂f_i/∂c_k| |c_k| (e.g. a decay k_d c_i next to a
    # supply of nearly the same size)
    terms = np.abs(J) @ np.abs(c)
    assert_matches_fd(J, central(lambda x: cs.rates(x[None], f2, p)[0], c, terms))
    assert_matches_fd(cs.d_params(c2, f2, p)[0],
                      central(lambda q: cs.rates(c2, cs.prescribe(f2, q), q)[0], p, terms))
    if cs.nf:  # ordinary columns act through prescribe; prescribed ones are set directly
        fd, noise = central(lambda g: cs.rates(c2, cs.prescribe(g[None], p), p)[0], f, terms)
        direct = central(lambda g: cs.rates(c2, g[None], p)[0], f, terms)
        cols = list(cs.prescribed_columns)
        fd[:, cols], noise[:, cols] = direct[0][:, cols], direct[1][:, cols]
        assert_matches_fd(cs.d_inputs(c2, f2, p)[0], (fd, noise))


@settings(max_examples=150, deadline=None)
@given(x=st.one_of(SMALL, UNIT), y=st.one_of(SMALL, UNIT), u=st.one_of(SMALL, UNIT), n=N_VALUES,
       frac=st.floats(0.3, 0.95))
def test_hill_probe_derivatives(compiled, x, y, u, n, frac):
    cs = compiled("hill_probe")
    assume(abs(u - y) > 1e-3 * max(u, y))  # Pos(u - y) has a kink at u = y
    p = np.array([n, frac * 0.5 ** (1 / n)])
    check_all_derivatives(cs, np.array([x, y]), np.array([u]), p)


@settings(max_examples=100, deadline=None)
@given(c=st.lists(st.one_of(SMALL, UNIT), min_size=4, max_size=4), z=st.floats(-2.0, 2.0),
       n=N_VALUES, frac=st.floats(0.3, 0.95), cmax=st.floats(0.1, 1.0))
def test_aneurysm_derivatives_through_prescribed_input(compiled, c, z, n, frac, cmax):
    cs = compiled("aneurysm_prescribed")
    c = np.array(c)
    assume(abs(hill_value(c[3], n, frac * 0.5 ** (1 / n)) - 1) > 1e-3)  # kink of Pos(1 - f)
    assume(abs(z) > 1e-3)
    p = np.array([n, frac * 0.5 ** (1 / n), 1.0, 1.0, cmax])
    f = cs.prescribe(np.array([[0.0, z]]), p)[0]
    check_all_derivatives(cs, c, f, p)


@settings(max_examples=50, deadline=None)
@given(c=st.lists(st.floats(0.0, 5.0), min_size=3, max_size=3),
       p=st.lists(st.floats(0.01, 3.0), min_size=6, max_size=6))
def test_mass_action_derivatives(compiled, c, p):
    check_all_derivatives(compiled("graft"), np.array(c), np.zeros(0), np.array(p))


@pytest.mark.parametrize("n", [0.5, 1.0, 1.2, 4.0, 8.0])
def test_hill_values_and_finite_derivatives_at_zero(compiled, n):
    cs = compiled("hill_probe")
    ec50 = 0.8 * 0.5 ** (1 / n)
    p = np.array([n, ec50])
    u = np.array([[0.0], [ec50], [1.0], [-0.3]])
    c = np.zeros((4, 2))
    np.testing.assert_allclose(cs.rates(c, u, p)[:, 0], [0.0, 0.5, 1.0, 0.0], atol=1e-14)
    for out in (cs.jacobian(c, u, p), cs.d_inputs(c, u, p), cs.d_params(c, u, p)):
        assert np.all(np.isfinite(out))
    assert np.all(cs.d_inputs(c, u, p)[[0, 3]] == 0.0)  # HillDc(c <= 0) = 0


def test_sparsity_pattern(compiled):
    expected = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 1, 1], [0, 1, 0, 1]], dtype=bool)
    np.testing.assert_array_equal(compiled("aneurysm").sparsity, expected)


def test_prescribe_fills_only_prescribed_columns(compiled):
    cs = compiled("aneurysm_prescribed")
    fields = cs.prescribe(np.array([[9.0, 0.0], [9.0, 1.5], [9.0, -1.5]]))
    np.testing.assert_allclose(fields[:, 0], 0.5 * np.exp(-np.abs(fields[:, 1]) ** 3 / 3))
    np.testing.assert_array_equal(fields[:, 1], [0.0, 1.5, -1.5])


def test_source_is_a_standalone_module(compiled, tmp_path):
    cs = compiled("aneurysm")
    imports = [ln for ln in cs.source.splitlines() if ln.startswith(("import ", "from "))]
    assert imports == ["import math", "import numpy as np", "from numba import njit"]
    path = tmp_path / "standalone_aneurysm.py"
    path.write_text(cs.source)
    namespace = {}
    exec(compile(path.read_text(), str(path), "exec"), namespace)
    c, f = np.full((3, 4), 0.3), np.array([[0.1], [0.5], [0.9]])
    out = np.empty((3, 4))
    namespace["rates"](c, f, cs.p_default, out)
    np.testing.assert_array_equal(out, cs.rates(c, f))
    assert "Hill(" in cs.source and "HillDc(" in cs.source


def test_undeclared_symbol_is_rejected(kernel_cache):
    a, k = sp.symbols("a k")
    bad = OdeSystem(states=(a,), inputs=(), params=(), param_values=(), rhs=(-k * a,))
    with pytest.raises(NetdslError, match="undeclared symbols: k"):
        compile_system(bad, kernel_cache)


def test_invalid_hill_parameters_are_rejected(compiled):
    cs = compiled("hill_probe")
    with pytest.raises(NetdslError, match="EC50"):
        cs.params([1.2, 0.6])


def test_constant_hill_parameters_print_as_literals(kernel_cache):
    a, u = sp.symbols("a u")
    system = OdeSystem(states=(a,), inputs=(u,), params=(), param_values=(),
                       rhs=(Hill(u, sp.Rational(6, 5), sp.Rational(1, 2)) - a,), name="literal")
    cs = compile_system(system, kernel_cache)
    assert cs.rates([[0.0]], [[0.5]])[0, 0] == pytest.approx(0.5, abs=1e-15)
