"""Tape kernels for large systems: expressions as data that one generic njit interpreter runs.

numba compiles roughly a hundred generated lines per second, so a system with thousands of
entries is not printed as code: its expressions become a tape of instructions (hash-consed,
so common subexpressions are evaluated once) that one generic njit interpreter runs. The
interpreter's size does not depend on the network, so the compile time is bounded; the tape
is data (module constants), linear in the size of the expressions.

``tape_kernels(system, d)`` gives the constant lines and kernel texts of rates, jacobian,
jacobian_values, d_inputs and d_params (same signatures as the printed kernels, see
``numba_printer``); the module that holds them also needs ``PREAMBLE`` and ``INTERPRETER``.
"""

from __future__ import annotations

import sympy as sp

from netdsl.codegen.derive import Derivatives
from netdsl.codegen.numba_helpers import JIT
from netdsl.network.odesystem import OdeSystem

OPS = ("add", "sub", "mul", "div", "neg", "const", "pow", "exp", "log", "sqrt", "abs", "sin",
       "cos", "tan", "tanh", "min", "max", "sign", "Pos", "Step", "Hill", "HillDc", "square")
_OP = {name: k for k, name in enumerate(OPS)}
_UNARY = {sp.exp: "exp", sp.log: "log", sp.Abs: "abs", sp.sin: "sin", sp.cos: "cos",
          sp.tan: "tan", sp.tanh: "tanh", sp.sign: "sign"}

INTERPRETER = f"""
{JIT}
def _run(code, consts, r, base):
    \"\"\"Execute a tape: instruction k (op, a, b, c) writes register base + k.\"\"\"
    for k in range(code.shape[0] // 4):
        op = code[4 * k]
        a = code[4 * k + 1]
        b = code[4 * k + 2]
        if op == 2:
            v = r[a] * r[b]
        elif op == 0:
            v = r[a] + r[b]
        elif op == 1:
            v = r[a] - r[b]
        elif op == 5:
            v = consts[a]
        elif op == 4:
            v = -r[a]
        elif op == 3:
            v = r[a] / r[b]
        elif op == 22:
            v = r[a] * r[a]
        elif op == 6:
            v = r[a] ** r[b]
        elif op == 7:
            v = math.exp(r[a])
        elif op == 8:
            v = math.log(r[a])
        elif op == 9:
            v = math.sqrt(r[a])
        elif op == 10:
            v = abs(r[a])
        elif op == 11:
            v = math.sin(r[a])
        elif op == 12:
            v = math.cos(r[a])
        elif op == 13:
            v = math.tan(r[a])
        elif op == 14:
            v = math.tanh(r[a])
        elif op == 15:
            v = min(r[a], r[b])
        elif op == 16:
            v = max(r[a], r[b])
        elif op == 17:
            x = r[a]
            v = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
        elif op == 18:
            v = Pos(r[a])
        elif op == 19:
            v = Step(r[a])
        elif op == 20:
            v = Hill(r[a], r[b], r[code[4 * k + 3]])
        else:
            v = HillDc(r[a], r[b], r[code[4 * k + 3]])
        r[base + k] = v


{JIT}
def _load(r, c, fields, p):
    \"\"\"Registers 0.. hold c[ns], then fields[nf], then p[np].\"\"\"
    ns = c.shape[0]
    nf = fields.shape[0]
    for k in range(ns):
        r[k] = c[k]
    for k in range(nf):
        r[ns + k] = fields[k]
    for k in range(p.shape[0]):
        r[ns + nf + k] = p[k]
"""


class UnsupportedNode(Exception):
    """An expression node the tape cannot represent (the kernels are printed instead)."""


class Tape:
    """Instructions computing a list of expressions: ``code`` ints [4 * n] (op, a, b, c per
    instruction), ``consts`` float64, and the register of each expression (``outputs``).

    Registers 0 .. base-1 are the inputs (states, input columns, params); instruction k
    writes register base + k.
    """

    def __init__(self, system: OdeSystem, exprs: list[sp.Expr]):
        symbols = system.states + system.inputs + system.params
        self.base = len(symbols)
        self._reg: dict = {s: k for k, s in enumerate(symbols)}
        self.code: list[int] = []
        self.consts: list[float] = []
        self._const: dict[float, int] = {}
        self.outputs = [self._emit(e) for e in exprs]

    @property
    def registers(self) -> int:
        return self.base + len(self.code) // 4

    def _op(self, name: str, a: int, b: int = 0, c: int = 0) -> int:
        self.code += (_OP[name], a, b, c)
        return self.base + len(self.code) // 4 - 1

    def _number(self, value: float) -> int:
        if value not in self._const:
            self._const[value] = len(self.consts)
            self.consts.append(value)
        return self._op("const", self._const[value])

    def _emit(self, e: sp.Expr) -> int:
        reg = self._reg.get(e)
        if reg is None:
            reg = self._reg[e] = self._build(e)
        return reg

    def _fold(self, name: str, args) -> int:
        reg = self._emit(args[0])
        for a in args[1:]:
            reg = self._op(name, reg, self._emit(a))
        return reg

    def _build(self, e: sp.Expr) -> int:
        if e.is_Number or e.is_NumberSymbol:
            value = float(e)
            reg = self._reg.get(("num", value))
            if reg is None:
                reg = self._reg[("num", value)] = self._number(value)
            return reg
        if e.is_Symbol:
            raise UnsupportedNode(f"unknown symbol {e}")
        if e.is_Add:
            plus = [a for a in e.args if not _negated(a)]
            minus = [-a for a in e.args if _negated(a)]
            if not plus:
                return self._op("neg", self._fold("add", minus))
            reg = self._fold("add", plus)
            for a in minus:
                reg = self._op("sub", reg, self._emit(a))
            return reg
        if e.is_Mul:
            coeff, rest = e.as_coeff_Mul()
            if coeff == -1:
                return self._op("neg", self._emit(rest))
            return self._fold("mul", e.args)
        if e.is_Pow:
            base, exp = e.args
            if exp == 2:
                return self._op("square", self._emit(base))
            if exp == -1:
                return self._op("div", self._emit(sp.Integer(1)), self._emit(base))
            if exp == sp.Rational(1, 2):
                return self._op("sqrt", self._emit(base))
            return self._op("pow", self._emit(base), self._emit(exp))
        if type(e) in _UNARY:
            return self._op(_UNARY[type(e)], self._emit(e.args[0]))
        if isinstance(e, (sp.Min, sp.Max)):
            return self._fold("min" if isinstance(e, sp.Min) else "max", e.args)
        name = type(e).__name__
        if name in ("Pos", "Step") and len(e.args) == 1:
            return self._op(name, self._emit(e.args[0]))
        if name in ("Hill", "HillDc") and len(e.args) == 3:
            return self._op(name, *(self._emit(a) for a in e.args))
        raise UnsupportedNode(f"{name} is not a tape instruction")


def _negated(term: sp.Expr) -> bool:
    return term.is_Mul and term.args[0].is_Number and term.args[0] < 0


#: Elements per int32 array constant: numba freezes global arrays below 1 MB into the machine
#: code (cacheable); larger ones become run-time pointers, and the kernel is then not cached.
PIECE = 200_000
_CODE_PIECE = PIECE // 4 * 4  # whole instructions per piece of code


def _pieces(length: int, size: int):
    """(m, start) of the pieces of at most ``size`` elements of a sequence (at least one)."""
    return enumerate(range(0, max(length, 1), size))


def _int_array(values) -> str:
    """Source of an int32 array constant (parsed from one string: fast to compile and load)."""
    values = list(values)
    if not values:
        return "np.zeros(0, dtype=np.int32)"
    return f'np.fromstring("{" ".join(map(str, values))}", dtype=np.int32, sep=" ")'


def _tape_constants(tape_name: str, tape: Tape, rows=(), cols=(), matrix: bool = False
                    ) -> list[str]:
    """Constants of one tape, in pieces of at most PIECE elements: {tape_name}_CODE_m (4
    ints per instruction), {tape_name}_CONSTS, and per output piece _OUT_m (registers) and,
    for a ``matrix`` kernel, _ROWS_m, _COLS_m (the outputs' positions ``rows``, ``cols``)."""
    lines = [f"{tape_name}_CONSTS = np.array({tuple(tape.consts)!r}, dtype=np.float64)"]
    for m, start in _pieces(len(tape.code), _CODE_PIECE):
        lines.append(f"{tape_name}_CODE_{m} = {_int_array(tape.code[start:start + _CODE_PIECE])}")
    for m, start in _pieces(len(tape.outputs), PIECE):
        piece = slice(start, start + PIECE)
        lines.append(f"{tape_name}_OUT_{m} = {_int_array(tape.outputs[piece])}")
        if matrix:
            lines += [f"{tape_name}_ROWS_{m} = {_int_array(list(rows)[piece])}",
                      f"{tape_name}_COLS_{m} = {_int_array(list(cols)[piece])}"]
    return lines


_FLAT = "out[i, {off} + k] = r[{T}_OUT_{m}[k]]"
_MATRIX = "out[i, {T}_ROWS_{m}[k], {T}_COLS_{m}[k]] = r[{T}_OUT_{m}[k]]"


def _tape_kernel(name: str, doc: str, tape_name: str, tape: Tape, write: str,
                 zero_fill: bool) -> str:
    """An njit kernel running tape ``tape_name`` per point; ``write`` (a format string of
    T = output piece name, m = piece, off = its first output) stores output off + k, whose
    value is in register {T}_OUT_{m}[k]."""
    lines = [JIT, f"def {name}(c, fields, p, out):", f'    """{doc}"""',
             f"    r = np.empty({tape.registers})",
             "    for i in range(c.shape[0]):",
             "        _load(r, c[i], fields[i], p)"]
    for m, start in _pieces(len(tape.code), _CODE_PIECE):
        lines.append(f"        _run({tape_name}_CODE_{m}, {tape_name}_CONSTS, r, "
                     f"{tape.base + start // 4})")
    if zero_fill:
        lines.append("        out[i, ...] = 0.0")
    for m, start in _pieces(len(tape.outputs), PIECE):
        lines += [f"        for k in range({tape_name}_OUT_{m}.shape[0]):",
                  "            " + write.format(T=tape_name, m=m, off=start)]
    return "\n".join(lines)


def _matrix_tape(system: OdeSystem, tape_name: str, entries: dict[tuple[int, int], sp.Expr]
                 ) -> tuple[Tape, list[str]]:
    """The tape of a matrix's non-zero ``entries`` {(row, col): expr} and its constants."""
    tape = Tape(system, list(entries.values()))
    rows, cols = zip(*entries) if tape.outputs else ((), ())
    return tape, _tape_constants(tape_name, tape, rows, cols, matrix=True)


def tape_kernels(system: OdeSystem, d: Derivatives) -> tuple[list[str], list[str]]:
    """(constant lines, kernels) of rates, jacobian, jacobian_values, d_inputs, d_params as
    tapes; raises UnsupportedNode when some expression is not representable."""
    ns, nf, npar = len(system.states), len(system.inputs), len(system.params)
    rates = Tape(system, list(d.rates))
    jac, jac_consts = _matrix_tape(system, "_JAC", d.jacobian_entries)
    dx, dx_consts = _matrix_tape(system, "_DX", d.d_inputs_entries)
    dp, dp_consts = _matrix_tape(system, "_DP", d.d_params_entries)
    consts = _tape_constants("_RATES", rates) + jac_consts + dx_consts + dp_consts
    kernels = [
        _tape_kernel("rates", f"dc/dt per point: out[N, {ns}] (1/year).", "_RATES", rates,
                     _FLAT, False),
        _tape_kernel("jacobian", f"d rates / d c: out[N, {ns}, {ns}] (dense).", "_JAC", jac,
                     _MATRIX, True),
        _tape_kernel("jacobian_values", f"d rates / d c in CSR order (JAC_INDPTR, JAC_INDICES): "
                     f"out[N, {len(jac.outputs)}].", "_JAC", jac, _FLAT, False),
        _tape_kernel("d_inputs", f"d rates / d fields (after prescribe): out[N, {ns}, {nf}].",
                     "_DX", dx, _MATRIX, len(dx.outputs) < ns * nf),
        _tape_kernel("d_params", f"d rates / d p: out[N, {ns}, {npar}].", "_DP", dp, _MATRIX,
                     len(dp.outputs) < ns * npar),
    ]
    return consts, kernels
