"""Symbolic derivation of everything the kernels evaluate, done once per system.

Given dc/dt = f(c, x, p) (states c[ns], input columns x[nf], params p[np]):

- ``rates``     f                                   (ns expressions)
- ``jacobian``  df/dc                               (ns x ns)
- ``d_inputs``  df/dx                               (ns x nf)
- ``d_params``  df/dp                               (ns x np)
- ``prescribe`` column -> expression of the non-prescribed inputs and params

Prescribed columns are themselves functions of other inputs (x_q = g_q(x, p)). ``d_inputs`` and
``d_params`` are the derivatives of f *after* ``prescribe`` has filled those columns: for an
ordinary column j, df/dx_j + sum_q df/dx_q dg_q/dx_j; for a prescribed column q, the partial
df/dx_q (the rate's response when that column is set directly, as in an equilibrium sweep over
a prescribed species). Likewise df/dp includes the dependence through g_q.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from netdsl.codegen.printing import Progress
from netdsl.errors import NetdslError
from netdsl.network.odesystem import OdeSystem

#: Number of derivations done in this process (tests use it to prove cache reuse).
DERIVATIONS = 0

#: Systems with more states than this report the derivation's progress on stderr.
PROGRESS_ROWS = 1000


Entries = dict  # (row, column) -> non-zero sympy expression, keys in row-major (CSR) order


@dataclass(frozen=True)
class Derivatives:
    """The derivatives of one system, stored sparsely: only structurally non-zero entries.

    ``jacobian_entries`` etc. map (row, column) to the expression, in row-major order;
    ``jacobian``, ``d_inputs``, ``d_params`` are the same as sympy (sparse) matrices.
    """

    rates: tuple[sp.Expr, ...]
    jacobian_entries: Entries
    d_inputs_entries: Entries
    d_params_entries: Entries
    prescribe: dict[int, sp.Expr]
    shape: tuple[int, int, int]  # (ns, nf, np)

    @cached_property
    def jacobian(self) -> sp.SparseMatrix:
        """d rates / d c, ns x ns."""
        return sp.SparseMatrix(self.shape[0], self.shape[0], self.jacobian_entries)

    @cached_property
    def d_inputs(self) -> sp.SparseMatrix:
        """d rates / d fields (after prescribe), ns x nf."""
        return sp.SparseMatrix(self.shape[0], self.shape[1], self.d_inputs_entries)

    @cached_property
    def d_params(self) -> sp.SparseMatrix:
        """d rates / d p, ns x np."""
        return sp.SparseMatrix(self.shape[0], self.shape[2], self.d_params_entries)

    @cached_property
    def pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR pattern of the Jacobian: (indptr int64 [ns + 1], indices int64 [nnz])."""
        ns = self.shape[0]
        rows = np.fromiter((i for i, _ in self.jacobian_entries), np.int64,
                           len(self.jacobian_entries))
        indices = np.fromiter((j for _, j in self.jacobian_entries), np.int64,
                              len(self.jacobian_entries))
        indptr = np.zeros(ns + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=ns), out=indptr[1:])
        return indptr, indices

    @property
    def sparsity(self) -> np.ndarray:
        """Structural non-zeros of the Jacobian, bool [ns, ns] (dense: small systems only)."""
        return dense_pattern(*self.pattern)


def dense_pattern(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """The bool [ns, ns] matrix of a square CSR pattern (indptr [ns + 1], indices [nnz])."""
    ns = len(indptr) - 1
    out = np.zeros((ns, ns), dtype=bool)
    out[np.repeat(np.arange(ns), np.diff(indptr)), indices] = True
    return out


def _check_symbols(system: OdeSystem) -> None:
    known = set(system.states) | set(system.inputs) | set(system.params)
    for target, expr in zip(system.states, system.rhs):
        unknown = expr.free_symbols - known
        if unknown:
            names = ", ".join(sorted(s.name for s in unknown))
            raise NetdslError(f"rate of {target.name} uses undeclared symbols: {names}")
    for target, expr in system.prescribed.items():
        if target not in system.inputs:
            raise NetdslError(f"prescribed symbol {target.name} is not an input")
        if expr.free_symbols & set(system.states):
            raise NetdslError(f"prescribed input {target.name} must not depend on states")
        unknown = expr.free_symbols - known
        if unknown:
            names = ", ".join(sorted(s.name for s in unknown))
            raise NetdslError(f"prescribed input {target.name} uses undeclared symbols: {names}")
    if len(system.param_values) != len(system.params):
        raise NetdslError("param_values must have one value per param")


def _terms(expr: sp.Expr) -> list[tuple[sp.Expr, set]]:
    """The summands of expr, each with its free symbols (computed once)."""
    args = expr.args if expr.is_Add else (expr,)
    return [(a, a.free_symbols) for a in args]


def _monomial_diff(term: sp.Expr, x: sp.Symbol) -> sp.Expr | None:
    """d term / dx when term is a monomial (number * symbols ** integers), else None.

    The same canonical expression sympy's diff gives (e x**(e-1) times the other factors),
    without its general machinery: mass-action rates are all monomials.
    """
    factors = term.args if term.is_Mul else (term,)
    others, power = [], None
    for a in factors:
        if a == x:
            power = 1
        elif a.is_Pow and a.exp.is_Integer and a.base.is_Symbol:
            if a.base == x:
                power = int(a.exp)
            else:
                others.append(a)
        elif a.is_Number or a.is_Symbol:
            others.append(a)
        else:
            return None
    if power is None:
        return None
    return sp.Mul(sp.Integer(power), x ** (power - 1), *others)


def _diff1(term: sp.Expr, x: sp.Symbol) -> sp.Expr:
    d = _monomial_diff(term, x)
    return term.diff(x) if d is None else d


def _merge_powers(expr: sp.Expr) -> sp.Expr:
    """b**e * b**-k -> b**(e - k) for a symbolic exponent e: sympy writes d(b**e)/db as
    e b**e / b, which is 0/0 (NaN) at b = 0 where e b**(e-1) is finite for e >= 1 (a Jacobian
    entry at a species that starts at 0)."""
    def paired(m) -> bool:
        if not m.is_Mul:
            return False
        symbolic = {a.base for a in m.args if a.is_Pow and not a.exp.is_Number}
        return any(a.is_Pow and a.exp.is_Integer and a.exp < 0 and a.base in symbolic
                   for a in m.args)
    if all(a.exp.is_Number for a in expr.atoms(sp.Pow)):
        return expr
    return expr.replace(paired, lambda m: sp.powsimp(m, combine="exp", deep=False))


def _diff(terms: list[tuple[sp.Expr, set]], x: sp.Symbol) -> sp.Expr:
    """d(sum of terms)/dx, differentiating only the terms that contain x (same result as
    sympy's diff of the sum, which differentiates every term)."""
    parts = [_diff1(a, x) for a, free in terms if x in free]
    return parts[0] if len(parts) == 1 else sp.Add(*parts)


class _Index:
    """Positions of a list of symbols: ``index[symbol] -> k`` and ``symbols[k]``."""

    def __init__(self, symbols):
        self.symbols = list(symbols)
        self.index = {s: k for k, s in enumerate(self.symbols)}


def _gradient(terms, free: set, wrt: _Index) -> dict[int, sp.Expr]:
    """{k: d expr / d wrt.symbols[k]} (non-zero only) for the symbols of wrt in free."""
    out = {}
    for k in sorted(wrt.index[s] for s in free if s in wrt.index):
        d = _diff(terms, wrt.symbols[k])
        if d != 0:
            out[k] = d
    return out


class _RealSystem:
    """The system's rates and symbols made real-valued (so d|x|/dx = sign(x), not re/im), and
    ``back``, the map to the original symbols."""

    def __init__(self, system: OdeSystem):
        symbols = system.states + system.inputs + system.params
        real = {s: sp.Symbol(s.name, real=True) for s in symbols if not s.is_real}
        self.back = {r: s for s, r in real.items()}
        self.rates = [e.xreplace(real) for e in system.rhs]
        self.states, self.inputs, self.params = (
            [real.get(s, s) for s in group]
            for group in (system.states, system.inputs, system.params))
        self.resolved = {real.get(s, s): e.xreplace(real)
                         for s, e in system.resolved_prescribed().items()}
        self.prescribed = [s for s in self.inputs if s in self.resolved]


class _ChainRule:
    """The terms through the prescribed columns x_q = g_q(x, p) of a row's d_inputs and
    d_params: + sum_q df/dx_q dg_q/dx_j (ordinary columns j) and dg_q/dp_k."""

    def __init__(self, real: _RealSystem, input_ix: _Index, param_ix: _Index):
        resolved, prescribed = real.resolved, real.prescribed
        self.prescribed_ix = _Index(prescribed)
        ordinary_ix = _Index([x for x in real.inputs if x not in resolved])
        g_terms = [_terms(resolved[q]) for q in prescribed]
        self.dg_dx = [_gradient(t, resolved[q].free_symbols, ordinary_ix)
                      for t, q in zip(g_terms, prescribed)]
        self.dg_dp = [_gradient(t, resolved[q].free_symbols, param_ix)
                      for t, q in zip(g_terms, prescribed)]
        self.ordinary_column = [input_ix.index[x] for x in ordinary_ix.symbols]

    def apply(self, terms, free: set, row_x: dict, row_p: dict) -> None:
        """Add the chain-rule terms of one rate (its ``terms`` and ``free`` symbols) to its
        gradients row_x (by input column) and row_p (by parameter), in place."""
        df_dq = _gradient(terms, free, self.prescribed_ix)
        for target, dg, column in ((row_x, self.dg_dx, self.ordinary_column),
                                   (row_p, self.dg_dp, None)):
            extra: dict[int, list] = {}
            for q, dfq in df_dq.items():
                for k, dgk in dg[q].items():
                    extra.setdefault(k if column is None else column[k], []).append(dfq * dgk)
            for k, products in extra.items():
                total = target.get(k, sp.Integer(0)) + sp.Add(*products)
                if total != 0:
                    target[k] = total
                else:
                    target.pop(k, None)


def derive(system: OdeSystem, progress: bool | None = None) -> Derivatives:
    """All derivatives of one system (see module docstring); raises NetdslError if ill-formed.

    Sparse: row i is differentiated only by the symbols its rate contains, so the cost is
    linear in the size of the rates. progress (default: more than PROGRESS_ROWS states)
    reports on stderr.
    """
    global DERIVATIONS
    _check_symbols(system)
    DERIVATIONS += 1
    real = _RealSystem(system)
    f = real.rates
    state_ix, input_ix, param_ix = _Index(real.states), _Index(real.inputs), _Index(real.params)
    chain = _ChainRule(real, input_ix, param_ix)
    jac, dx, dp = {}, {}, {}
    show = len(f) > PROGRESS_ROWS if progress is None else progress
    report = Progress("deriving Jacobian and sensitivities (rows)", len(f)) if show else None
    for i, fi in enumerate(f):
        terms, free = _terms(fi), fi.free_symbols
        for j, e in _gradient(terms, free, state_ix).items():
            jac[i, j] = _merge_powers(e)       # states start at 0, parameters do not
        row_x = _gradient(terms, free, input_ix)
        row_p = _gradient(terms, free, param_ix)
        chain.apply(terms, free, row_x, row_p)
        dx.update({(i, k): e for k, e in sorted(row_x.items())})
        dp.update({(i, k): e for k, e in sorted(row_p.items())})
        if report is not None:
            report.advance()
    if report is not None:
        report.done()
    unreal = lambda entries: {k: e.xreplace(real.back) for k, e in entries.items()}  # noqa: E731
    return Derivatives(
        rates=tuple(e.xreplace(real.back) for e in f),
        jacobian_entries=unreal(jac),
        d_inputs_entries=unreal(dx),
        d_params_entries=unreal(dp),
        prescribe={real.inputs.index(s): real.resolved[s].xreplace(real.back)
                   for s in real.prescribed},
        shape=(len(real.states), len(real.inputs), len(real.params)),
    )
