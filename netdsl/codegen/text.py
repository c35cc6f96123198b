"""Readable renderings of a system: plain-text and LaTeX equations, Jacobian sparsity pattern."""

from __future__ import annotations

import textwrap

import numpy as np
from sympy.printing.latex import LatexPrinter
from sympy.printing.str import StrPrinter

from netdsl.network.odesystem import OdeSystem


class _Latex(LatexPrinter):
    """LaTeX with Hill, HillDc, Pos and Step as named functions."""

    def _named(self, name: str, expr) -> str:
        args = ", ".join(self._print(a) for a in expr.args)
        return rf"\operatorname{{{name}}}\left({args}\right)"

    def _print_Hill(self, expr, exp=None):
        return self._named("Hill", expr)

    def _print_HillDc(self, expr, exp=None):
        return self._named("Hill'", expr)

    def _print_Pos(self, expr, exp=None):
        return self._named("Pos", expr)

    def _print_Step(self, expr, exp=None):
        return self._named("Step", expr)


def equations_text(system: OdeSystem) -> str:
    """One line per state, ``d<state>/dt = <rhs>``, then ``<input> = <expr>`` per prescribed."""
    p = StrPrinter()  # special functions print by name: Hill(c, n, EC50), Pos(x)
    lines = [f"d{s.name}/dt = {p.doprint(e)}" for s, e in zip(system.states, system.rhs)]
    lines += [f"{s.name} = {p.doprint(e)}" for s, e in system.prescribed.items()]
    return "\n".join(lines)


def equations_latex(system: OdeSystem) -> str:
    """An ``aligned`` LaTeX block of the same equations."""
    p = _Latex()
    rows = [rf"\frac{{d {p.doprint(s)}}}{{dt}} &= {p.doprint(e)}"
            for s, e in zip(system.states, system.rhs)]
    rows += [rf"{p.doprint(s)} &= {p.doprint(e)}" for s, e in system.prescribed.items()]
    return "\\begin{aligned}\n" + " \\\\\n".join(rows) + "\n\\end{aligned}"


#: Above this many species the pattern is listed row by row instead of drawn as a table.
TABLE_SPECIES = 60


def sparsity_text(sparsity, names) -> str:
    """Jacobian pattern: row i = d(rate of names[i]), 'x' where it depends on column j.

    sparsity: bool [ns, ns] or a scipy sparse matrix. Columns are headed by the names when
    every name is one character, else by numbers 1..ns with a legend below. Above
    TABLE_SPECIES species, one line per row lists the species it depends on.
    """
    names = tuple(names)
    if not names:
        return "(no solved species)"
    if hasattr(sparsity, "tocsr"):
        import scipy.sparse

        csr = scipy.sparse.csr_array(sparsity)
        rows = [csr.indices[csr.indptr[i]:csr.indptr[i + 1]] for i in range(len(names))]
    else:
        dense = np.asarray(sparsity, dtype=bool).reshape(len(names), len(names))
        rows = [np.flatnonzero(r) for r in dense]
    if len(names) > TABLE_SPECIES:
        nnz = sum(len(r) for r in rows)
        lines = [f"{len(names)} x {len(names)}, {nnz} non-zeros; d(rate of row)/d(species):"]
        lines += [f"{n}: " + ", ".join(names[j] for j in sorted(r)) for n, r in zip(names, rows)]
        return "\n".join(lines)
    width = max(len(n) for n in names) if names else 0
    short = all(len(n) == 1 for n in names)
    heads = list(names) if short else [str(k + 1) for k in range(len(names))]
    cell = max((len(h) for h in heads), default=1)
    head = " " * (width + 1) + " ".join(f"{h:>{cell}}" for h in heads)
    table = []
    for n, r in zip(names, rows):
        marks = ["."] * len(names)
        for j in r:
            marks[j] = "x"
        table.append(f"{n:>{width}} " + " ".join(f"{m:>{cell}}" for m in marks))
    legend = [] if short else textwrap.wrap(
        "columns: " + ", ".join(f"{k + 1} = {n}" for k, n in enumerate(names)), 96,
        subsequent_indent="  ", break_on_hyphens=False)
    return "\n".join([head] + table + legend)
