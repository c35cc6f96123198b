"""Large networks: sparse derivation, tape kernels against printed ones, bounded compiles."""

from __future__ import annotations

import importlib.util
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from netdsl.codegen import cache, compile_system, derive
from netdsl.codegen import numba_printer as printer
from netdsl.language.parser import parse_network

sys.path.insert(0, str(Path(__file__).parents[2] / "benchmarks"))
from compile_scaling import chain_network  # noqa: E402


def random_network(n: int, reactions: int, seed: int) -> str:
    """Mass action (uni/bimolecular, reversible, squared) plus a few Hill rules."""
    rng = random.Random(seed)
    lines = ["param ka = 0.7", "param kb = 1.3", "param kc = 0.4", "param kd = 2 * kc",
             "species " + ", ".join(f"S{i} [init = {0.2 + 0.05 * i:g}]" for i in range(n)),
             "-> S0 @ ka"]
    for _ in range(reactions):
        a, b, c = (rng.randrange(n) for _ in range(3))
        kind = rng.randrange(5)
        if kind == 0:
            lines.append(f"S{a} + S{b} <-> S{c} @ ka, kb")
        elif kind == 1:
            lines.append(f"2 S{a} -> S{b} @ kc")
        elif kind == 2:
            lines.append(f"S{a} -> S{b} + S{c} @ kd")
        elif kind == 3:
            lines.append(f"S{a} -> @ kb")
        else:
            lines.append(f"S{a} & !S{b} => S{c} [n = 1.4, EC50 = 0.4]")
    return "\n".join(lines) + "\n"


def load(source: str, name: str, directory: Path):
    return cache.load_module(source, name, directory=directory)


@pytest.fixture(scope="module")
def random_system():
    return parse_network(random_network(12, 40, seed=3), "random.net").to_ode_system()


def test_sparse_derivatives_match_dense_sympy(random_system):
    import sympy as sp

    s = random_system
    d = derive.derive(s)
    dense = sp.Matrix(s.rhs).jacobian(s.states)
    assert d.jacobian == dense
    assert d.sparsity.tolist() == [[dense[i, j] != 0 for j in range(dense.cols)]
                                   for i in range(dense.rows)]
    assert d.d_params == sp.Matrix(s.rhs).jacobian(s.params)


@pytest.fixture(scope="module")
def both_kernels(random_system, tmp_path_factory):
    """(printed, tape) kernel modules of the same random system."""
    directory = tmp_path_factory.mktemp("scaling_kernels")
    d = derive.derive(random_system)
    printed = printer.module_source(random_system, d)
    saved = printer.TAPE_ENTRIES
    printer.TAPE_ENTRIES = 0
    try:
        tape = printer.module_source(random_system, d)
    finally:
        printer.TAPE_ENTRIES = saved
    assert "_run(" not in printed and "_run(" in tape
    return load(printed, "netdsl_test_printed", directory), load(tape, "netdsl_test_tape",
                                                                   directory)


def point(system, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.1, 0.9, (3, len(system.states))), np.zeros((3, len(system.inputs)))


def evaluate(module, name, c, f, p, shape):
    out = np.full(shape, np.nan)
    getattr(module, name)(c, f, p, out)
    return out


def test_tape_kernels_equal_printed_kernels(random_system, both_kernels):
    s = random_system
    c, f = point(s)
    p = np.array(s.param_values)
    ns, npar, nnz = len(s.states), len(s.params), both_kernels[0].NNZ
    for name, shape in [("rates", (3, ns)), ("jacobian", (3, ns, ns)),
                        ("jacobian_values", (3, nnz)), ("d_params", (3, ns, npar))]:
        a, b = (evaluate(m, name, c, f, p, shape) for m in both_kernels)
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-14, err_msg=name)


@pytest.mark.parametrize("which", [0, 1], ids=["printed", "tape"])
def test_sparse_jacobian_is_dense_jacobian_and_finite_differences(random_system, both_kernels,
                                                                   which):
    s, m = random_system, both_kernels[which]
    c, f = point(s, seed=1)
    p = np.array(s.param_values)
    ns = len(s.states)
    dense = evaluate(m, "jacobian", c, f, p, (3, ns, ns))
    values = evaluate(m, "jacobian_values", c, f, p, (3, m.NNZ))
    rows = np.repeat(np.arange(ns), np.diff(m.JAC_INDPTR))
    scattered = np.zeros_like(dense)
    scattered[:, rows, np.array(m.JAC_INDICES)] = values
    np.testing.assert_array_equal(scattered, dense)          # same numbers, bit for bit
    h = 1e-6
    for k in range(ns):
        cp, cm = c.copy(), c.copy()
        cp[:, k] += h
        cm[:, k] -= h
        fd = (evaluate(m, "rates", cp, f, p, (3, ns)) - evaluate(m, "rates", cm, f, p, (3, ns)))
        np.testing.assert_allclose(dense[:, :, k], fd / (2 * h), rtol=1e-6, atol=1e-7)


def test_chain_of_1000_species_compiles_to_tape_kernels(tmp_path):
    """Structure, not wall time (timings: benchmarks/compile_scaling.py)."""
    net = parse_network(chain_network(1000), "chain1000.net")
    system = net.to_ode_system()
    assert len(system.states) == 1000 and len(system.params) == 3001
    cs = compile_system(system, tmp_path)
    assert cs.ns == 1000 and cs.nnz == 3 * 1000 - 2
    assert "def _run(" in cs.source and "def _rates_0" not in cs.source
    indptr, indices = cs.jacobian_indptr, cs.jacobian_indices
    assert indptr[-1] == cs.nnz and list(indices[indptr[1]:indptr[2]]) == [0, 1, 2]
    c = np.full((1, 1000), 0.5)
    J = cs.jacobian_csr(c, np.zeros((1, 0)))
    p = cs.p_default
    # row 1 (S_1): kf_0 S_0 - kr_0 S_1 - kf_1 S_1 + kr_1 S_2 - kd_1 S_1
    kf, kr, kd = p[1::3], p[2::3], p[3::3]
    assert J[1, 0] == kf[0] and J[1, 2] == kr[1]
    assert J[1, 1] == pytest.approx(-kr[0] - kf[1] - kd[1], rel=1e-15)
    r = cs.rates(c, np.zeros((1, 0)))
    assert r[0, 0] == pytest.approx(1.0 - 0.5 * (kf[0] + kd[0]) + 0.5 * kr[0], rel=1e-14)


def test_sparsity_text_of_many_species_lists_rows():
    from netdsl.codegen.text import sparsity_text

    names = tuple(f"S_{i}" for i in range(300))
    pattern = np.eye(300, dtype=bool) | np.eye(300, k=1, dtype=bool)
    lines = sparsity_text(pattern, names).splitlines()
    assert len(lines) < 400 and "S_0: S_0, S_1" in lines


@pytest.mark.slow
def test_sparse_well_mixed_integrator_matches_dense(random_system, tmp_path):
    from netdsl.chemistry.adaptive import integrate
    from netdsl.chemistry.sparse import integrate_sparse

    cs = compile_system(random_system, tmp_path)
    c0, row, t = np.array(random_system.initial), np.zeros(0), np.linspace(0.0, 2.0, 5)
    dense = integrate(cs, c0, row, None, t, rtol=1e-8, atol=1e-10)
    sparse = integrate_sparse(cs, c0, row, None, t, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(sparse, dense, rtol=1e-9, atol=1e-11)
