"""What the code printers (numba, UFL) share: local names for the system's symbols, float
literals, the special functions printed by name, printing errors as NetdslError, and the
progress report of long code generation."""

from __future__ import annotations

import sys
import time

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from netdsl.errors import NetdslError
from netdsl.network.odesystem import OdeSystem


def symbol_names(system: OdeSystem, input_prefix: str) -> dict[sp.Symbol, str]:
    """c_i for states, <input_prefix>_i for inputs, p_i for parameters (i: their position)."""
    names = {s: f"c_{i}" for i, s in enumerate(system.states)}
    names.update({s: f"{input_prefix}_{i}" for i, s in enumerate(system.inputs)})
    names.update({s: f"p_{i}" for i, s in enumerate(system.params)})
    return names


class NamedPrinter(PythonCodePrinter):
    """Python source in which symbols are local names, numbers float literals and Pos, Step,
    Hill, HillDc calls of same-named helpers the generated module defines."""

    def __init__(self, names: dict[sp.Symbol, str], strict: bool):
        super().__init__({"fully_qualified_modules": True, "strict": strict})
        self._names = names

    def _print_Symbol(self, expr):
        return self._names.get(expr, expr.name)

    _print_Dummy = _print_Symbol

    def _print_Rational(self, expr):
        return repr(float(expr))

    _print_Integer = _print_Float = _print_Rational

    def _print_special(self, expr):
        return f"{type(expr).__name__}({', '.join(self._print(a) for a in expr.args)})"

    _print_Pos = _print_Step = _print_Hill = _print_HillDc = _print_special


def print_or_fail(printer: NamedPrinter, expr: sp.Expr, language: str) -> str:
    """printer.doprint(expr); anything sympy raises becomes a NetdslError naming expr."""
    try:
        return printer.doprint(expr)
    except NetdslError:
        raise
    except Exception as exc:  # sympy raises several types for unsupported nodes
        raise NetdslError(f"cannot print {expr} as {language}: {exc}") from exc


def cse_code(exprs: list[sp.Expr], printer: NamedPrinter, language: str,
             optimizations: str | None) -> tuple[set, list[str], list[str]]:
    """(symbols used, ``t_k = ...`` lines of the cse temporaries, the code of each reduced
    expression) of ``exprs`` (sympy.cse with these pre-``optimizations``)."""
    temps = sp.numbered_symbols("t_")
    subs, reduced = sp.cse(exprs, symbols=temps, optimizations=optimizations) if exprs \
        else ([], [])
    used = set().union(*(e.free_symbols for e in reduced), *(e.free_symbols for _, e in subs))
    temporaries = [f"{printer.doprint(t)} = {print_or_fail(printer, e, language)}"
                   for t, e in subs]
    return used, temporaries, [print_or_fail(printer, e, language) for e in reduced]


def loads(symbols, used: set, template: str) -> list[str]:
    """``template.format(k=k)`` for each symbols[k] in ``used`` (e.g. "c_{k} = c[{k}]")."""
    return [template.format(k=k) for k, s in enumerate(symbols) if s in used]


class Progress:
    """Progress of a long compile step on stderr: a start line, at most one line per
    ``every`` seconds while it runs, and a closing line with the elapsed time."""

    def __init__(self, what: str, total: int, every: float = 5.0, stream=None):
        self.what, self.total, self.every, self.count = what, max(int(total), 1), every, 0
        self.stream = stream if stream is not None else sys.stderr
        self.start = self.last = time.perf_counter()
        self._say(f"{what} ({total} items)")

    def _say(self, text: str) -> None:
        print(f"netdsl: {text}", file=self.stream, flush=True)

    def note(self, text: str) -> None:
        """One line about the step (e.g. a finished part)."""
        self._say(f"{self.what}: {text}")

    def advance(self, n: int = 1) -> None:
        self.count += n
        now = time.perf_counter()
        if now - self.last >= self.every:
            self.last = now
            self._say(f"{self.what}: {min(self.count, self.total)}/{self.total} "
                      f"({100 * min(self.count, self.total) / self.total:.0f}%, "
                      f"{now - self.start:.0f} s)")

    def done(self) -> None:
        self._say(f"{self.what}: done in {time.perf_counter() - self.start:.1f} s")
