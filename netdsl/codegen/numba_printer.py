"""Print a system's derivatives as one standalone Python module of numba ``@njit`` kernels.

The module imports only math, numpy and numba. Kernels loop over N points (float64 throughout):

    rates(c[N, ns], fields[N, nf], p[np], out[N, ns])
    jacobian(c, fields, p, out[N, ns, ns])     d rates / d c
    jacobian_values(c, fields, p, out[N, nnz]) its non-zeros in CSR order (JAC_INDPTR, JAC_INDICES)
    d_inputs(c, fields, p, out[N, ns, nf])     d rates / d fields (after prescribe)
    d_params(c, fields, p, out[N, ns, np])     d rates / d p
    prescribe(fields[N, nf], p[np])            fills the prescribed columns in place

The special functions Pos, Step, Hill and HillDc are printed by name and defined as small njit
helpers in the preamble. Expressions go through ``sympy.cse`` and ``NumbaPrinter``; only the
module skeleton is a template. A kernel of more than CHUNK entries is split into per-point row
functions of at most CHUNK statements (numba's compile time is superlinear in a function's
length), and its dense ``jacobian`` then scatters ``jacobian_values``. Loops are serial: measured on the 2-core target for the
aneurysm network, prange (parallel=True) made rates + jacobian 15x slower at 5,330 points
(thread start-up dominates), 7% faster at 1e6 points, and compiled 40% slower.
"""

from __future__ import annotations

import sympy as sp

from netdsl import __version__
from netdsl.codegen import tape
from netdsl.codegen.derive import Derivatives
from netdsl.codegen.numba_helpers import JIT, PREAMBLE
from netdsl.codegen.printing import NamedPrinter, Progress, cse_code, loads, symbol_names
from netdsl.network.odesystem import OdeSystem

#: Bump whenever the generated text changes, so cached modules are regenerated.
PRINTER_VERSION = "4"

#: Largest number of statements printed into one numba function (before cse temporaries).
CHUNK = 200

#: Systems with more entries (rates + Jacobian + d_inputs + d_params non-zeros) are evaluated
#: by tapes (see ``tape``) instead of printed code, so numba's compile time stays bounded.
TAPE_ENTRIES = 2000

class NumbaPrinter(NamedPrinter):
    """Scalar numba code: symbols map to local names, rationals print as float literals."""

    def __init__(self, names: dict[sp.Symbol, str]):
        super().__init__(names, strict=True)

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.args
        if exp.is_Integer and 1 < abs(int(exp)) <= 4:
            # small integer powers stay integer so numba multiplies instead of calling pow
            text = f"{self.parenthesize(base, 200)}**{int(abs(exp))}"
            return text if exp > 0 else f"1.0/({text})"
        return super()._print_Pow(expr, rational=rational)

    def _print_sign(self, expr):
        x = self._print(expr.args[0])
        return f"(1.0 if {x} > 0.0 else (-1.0 if {x} < 0.0 else 0.0))"

    def _print_BooleanTrue(self, expr):
        return "True"

    def _print_BooleanFalse(self, expr):
        return "False"


def _assignments(targets: list[str], exprs: list[sp.Expr], printer: NumbaPrinter,
                 optimizations: str | None) -> tuple[set, list[str]]:
    """(symbols used, lines): the cse temporaries of ``exprs``, then target = reduced expr."""
    used, lines, codes = cse_code(exprs, printer, "numba code", optimizations)
    return used, lines + [f"{t} = {c}" for t, c in zip(targets, codes)]


def _param_loads(system: OdeSystem, used: set) -> list[str]:
    """p_k = p[k] for the parameters in ``used``."""
    return loads(system.params, used, "p_{k} = p[{k}]")


def _point_loads(system: OdeSystem, used: set, row: str) -> list[str]:
    """c_k, f_k of the states and input columns in ``used``; ``row`` indexes the point
    ("i, " inside a point loop, "" in a row function)."""
    return (loads(system.states, used, "c_{k} = c[" + row + "{k}]")
            + loads(system.inputs, used, "f_{k} = fields[" + row + "{k}]"))


def _kernel(name: str, args: str, doc: str, loop_array: str, targets: list[str],
            exprs: list[sp.Expr], system: OdeSystem, printer: NumbaPrinter,
            zero_fill: str | None = None) -> str:
    """One vectorised kernel: cse of ``exprs`` assigned to ``targets`` inside a point loop."""
    used, assignments = _assignments(targets, exprs, printer, "basic")
    lines = [JIT, f"def {name}({args}):", f'    """{doc}"""']
    lines += [f"    {line}" for line in _param_loads(system, used)]
    lines.append(f"    for i in range({loop_array}.shape[0]):")
    body = _point_loads(system, used, "i, ") + ([zero_fill] if zero_fill else []) + assignments
    lines += [f"        {b}" for b in body or ["pass"]]
    return "\n".join(lines)


def _row_function(name: str, targets: list[str], exprs: list[sp.Expr], system: OdeSystem,
                  printer: NumbaPrinter) -> str:
    """One chunk of a large kernel, for a single point: c[ns], fields[nf], p[np], out row."""
    # no "basic" pre-optimizations here: they cost 3/4 of cse's time on large rate sets
    used, assignments = _assignments(targets, exprs, printer, None)
    body = _param_loads(system, used) + _point_loads(system, used, "") + assignments
    return "\n".join([JIT, f"def {name}(c, fields, p, out):"] + [f"    {b}" for b in body])


def _chunked_kernel(name: str, doc: str, targets: list[str], exprs: list[sp.Expr],
                    system: OdeSystem, printer: NumbaPrinter, zero_fill: bool = False,
                    progress: Progress | None = None) -> str:
    """A kernel over N points that calls one row function per CHUNK targets.

    numba's compile time grows faster than linearly in the length of one function, so a large
    kernel is split into functions of at most CHUNK statements (each with its own cse), which
    numba compiles (and caches) one by one. ``targets`` index the row of out (``out[k]``,
    ``out[a, b]``).
    """
    parts, calls = [], []
    for n, start in enumerate(range(0, len(exprs), CHUNK)):
        helper = f"_{name}_{n}"
        parts.append(_row_function(helper, targets[start:start + CHUNK],
                                   exprs[start:start + CHUNK], system, printer))
        calls.append(f"        {helper}(ci, fi, p, oi)")
        if progress is not None:
            progress.advance(len(exprs[start:start + CHUNK]))
    lines = [JIT, f"def {name}(c, fields, p, out):", f'    """{doc}"""',
             "    for i in range(c.shape[0]):",
             "        ci, fi, oi = c[i], fields[i], out[i]"]
    if zero_fill:
        lines.append("        oi[...] = 0.0")
    return "\n\n\n".join(parts + ["\n".join(lines + calls)])


def _out_kernel(name: str, doc: str, index: list[str], exprs: list[sp.Expr],
                system: OdeSystem, printer: NumbaPrinter, zero_fill: bool = False,
                progress: Progress | None = None) -> str:
    """A kernel c, fields, p -> out[i, index[k]] = exprs[k] at every point i: row functions
    above CHUNK entries, else one loop. zero_fill clears out[i] first (a matrix's zeros)."""
    if len(exprs) > CHUNK:
        return _chunked_kernel(name, doc, [f"out[{j}]" for j in index], exprs, system,
                               printer, zero_fill=zero_fill, progress=progress)
    return _kernel(name, "c, fields, p, out", doc, "c", [f"out[i, {j}]" for j in index],
                   exprs, system, printer, zero_fill="out[i, :, :] = 0.0" if zero_fill else None)


def _vector_kernel(name: str, doc: str, exprs: list[sp.Expr], system: OdeSystem,
                   printer: NumbaPrinter, progress: Progress | None = None) -> str:
    """A kernel out[N, len(exprs)]: one value per expression (rates, Jacobian values)."""
    return _out_kernel(name, doc, [str(k) for k in range(len(exprs))], exprs, system, printer,
                       progress=progress)


def _matrix_kernel(name: str, doc: str, entries: dict, shape: tuple[int, int],
                   system: OdeSystem, printer: NumbaPrinter,
                   progress: Progress | None = None) -> str:
    """A dense kernel out[N, rows, cols] from its non-zero entries {(a, b): expr}."""
    keys = list(entries)
    return _out_kernel(name, doc, [f"{a}, {b}" for a, b in keys], [entries[k] for k in keys],
                       system, printer, zero_fill=len(keys) < shape[0] * shape[1],
                       progress=progress)


_SCATTER = f'''{JIT}
def jacobian(c, fields, p, out):
    """d rates / d c: out[N, {{ns}}, {{ns}}] (dense, from jacobian_values)."""
    values = np.empty((c.shape[0], {{nnz}}))
    jacobian_values(c, fields, p, values)
    for i in range(c.shape[0]):
        out[i, :, :] = 0.0
        for k in range({{nnz}}):
            out[i, _JAC_ROWS[k], _JAC_INDICES[k]] = values[i, k]'''


def _header(system: OdeSystem, d: Derivatives) -> list[str]:
    """Docstring, imports and the module constants (names, defaults, Jacobian pattern)."""
    indptr, indices = d.pattern
    return [
        f'"""netdsl {__version__} kernels for network {system.name!r} (printer {PRINTER_VERSION}).',
        "",
        "Columns: c[:, k] = STATES[k], fields[:, k] = INPUTS[k], p[k] = PARAMS[k]; float64.",
        "Parameter values are arguments (p), not part of the text: one module serves every value.",
        "Jacobian pattern (CSR): row i has entries JAC_INDPTR[i]:JAC_INDPTR[i + 1], columns",
        "JAC_INDICES[...]; jacobian_values(c, fields, p, out[N, NNZ]) gives them in that order.",
        '"""',
        "import math",
        "",
        "import numpy as np",
        "from numba import njit",
        "",
        f"STATES = {tuple(s.name for s in system.states)!r}",
        f"INPUTS = {tuple(s.name for s in system.inputs)!r}",
        f"PARAMS = {tuple(s.name for s in system.params)!r}",
        f"PRESCRIBED_COLUMNS = {tuple(sorted(d.prescribe))!r}",
        f"NNZ = {len(d.jacobian_entries)}",
        f"JAC_INDPTR = {tuple(int(v) for v in indptr)!r}",
        f"JAC_INDICES = {tuple(int(v) for v in indices)!r}",
        "_JAC_ROWS = np.repeat(np.arange(len(STATES)), np.diff(np.array(JAC_INDPTR, dtype=np.int64)))",
        "_JAC_INDICES = np.array(JAC_INDICES, dtype=np.int64)",
    ]


def _prescribe_kernel(system: OdeSystem, d: Derivatives, printer: NumbaPrinter) -> str:
    """prescribe(fields, p): fills the prescribed input columns in place."""
    cols = sorted(d.prescribe)
    return _kernel("prescribe", "fields, p",
                   f"Fill prescribed columns {cols} of fields[N, {len(system.inputs)}].",
                   "fields", [f"fields[i, {k}]" for k in cols], [d.prescribe[k] for k in cols],
                   system, printer)


def _printed_kernels(system: OdeSystem, d: Derivatives, printer: NumbaPrinter,
                     report: Progress | None) -> list[str]:
    """rates, jacobian, jacobian_values, d_inputs, d_params printed as code."""
    ns, nf, npar = len(system.states), len(system.inputs), len(system.params)
    jac = d.jacobian_entries
    rates = _vector_kernel("rates", f"dc/dt per point: out[N, {ns}] (1/year).", list(d.rates),
                           system, printer, progress=report)
    values = _vector_kernel("jacobian_values",
                            f"d rates / d c in CSR order (JAC_INDPTR, JAC_INDICES): "
                            f"out[N, {len(jac)}].", list(jac.values()), system, printer,
                            progress=report)
    if len(jac) > CHUNK:
        jacobian = _SCATTER.format(ns=ns, nnz=len(jac))
    else:
        jacobian = _matrix_kernel("jacobian", f"d rates / d c: out[N, {ns}, {ns}].", jac,
                                  (ns, ns), system, printer)
    if report is not None:
        report.advance(len(jac))
    d_inputs = _matrix_kernel("d_inputs", f"d rates / d fields (after prescribe): "
                              f"out[N, {ns}, {nf}].", d.d_inputs_entries, (ns, nf), system,
                              printer, report)
    d_params = _matrix_kernel("d_params", f"d rates / d p: out[N, {ns}, {npar}].",
                              d.d_params_entries, (ns, npar), system, printer, report)
    return [rates, jacobian, values, d_inputs, d_params]


def _module_text(header: list[str], preamble: str, kernels: list[str]) -> str:
    return "\n".join(header) + "\n\n" + preamble + "\n\n" + "\n\n\n".join(kernels) + "\n"


def module_source(system: OdeSystem, d: Derivatives, progress: bool | None = None) -> str:
    """Text of the standalone kernel module for ``system`` with derivatives ``d``.

    A system of more than TAPE_ENTRIES entries gets tape kernels (see ``tape``); if some
    expression has no tape instruction, kernels of more than CHUNK entries are printed as row
    functions (see ``_chunked_kernel``) and the dense ``jacobian`` scatters
    ``jacobian_values``. progress (default: when some kernel has more than CHUNK entries)
    reports on stderr.
    """
    printer = NumbaPrinter(symbol_names(system, "f"))
    sizes = (len(system.states), len(d.jacobian_entries), len(d.d_inputs_entries),
             len(d.d_params_entries))
    total = sum(sizes) + sizes[1]         # the Jacobian is printed twice (dense and values)
    show = max(sizes) > CHUNK if progress is None else progress
    report = Progress("printing kernels", total) if show else None
    header = _header(system, d)
    prescribe = _prescribe_kernel(system, d, printer)
    text = None
    if sum(sizes) > TAPE_ENTRIES:
        try:
            consts, kernels = tape.tape_kernels(system, d)
        except tape.UnsupportedNode:
            pass
        else:
            if report is not None:
                report.advance(total)
            text = _module_text(header + consts, PREAMBLE + tape.INTERPRETER,
                                kernels + [prescribe])
    if text is None:
        text = _module_text(header, PREAMBLE, _printed_kernels(system, d, printer, report)
                            + [prescribe])
    if report is not None:
        report.done()
    return text
