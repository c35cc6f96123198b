"""Constitutive law of kinematic growth: symbolic source of truth and compiled kernels.

Growth tensors (docs/theory.md §2.2; θ = growth stretch, n = unit direction, reference configuration):
  line    Fg = I + (θ−1) n⊗n           Jg = θ
  area    Fg = √θ I + (1−√θ) n⊗n       Jg = θ
  volume  Fg = θ I                      Jg = θ³   (all three stretches equal θ; not θ^(1/3))
  transverse Fg = θ I + (1−θ) n⊗n       Jg = θ²   (θ in both directions across n)
Elastic energy per unit intermediate volume (MPa): a `netdsl.mechanics.laws.Law`, written in the
invariants of Ce = FeᵀFe and of the fibre directions a, b of the intermediate configuration
(`invariants`), a = Fg a0/|Fg a0| for the reference direction a0 (fixed during a Newton solve,
θ being fixed; so is b); by default the
coupled compressible neo-Hookean (the paper's law)
  W(Fe) = c1 (I1 − 3) − 2 c1 ln Je + (K/2)(ln Je)²,   Fe = F Fg⁻¹,   Je = det Fe.
Energy per unit reference volume Ψ(F) = Jg W(F Fg⁻¹); first Piola–Kirchhoff P = ∂Ψ/∂F (MPa),
tangent A = ∂P/∂F (MPa), Cauchy σ = P Fᵀ / J (MPa).

`constitutive_expressions(growth)` returns the neo-Hookean's sympy expressions (for checks).
`compiled_law(law)` prints a law's (one generated module per law, through the code cache) with sympy's code printer after common-subexpression
elimination into numba functions; nothing is differentiated by hand. The derivatives are taken by
sympy with respect to the entries of Fe, then composed with ∂Fe/∂F (also by sympy), so the printed
code stays small: P_iJ = Jg ∂W/∂Fe_iM G_JM, A_iJkL = Jg ∂²W/∂Fe_iM∂Fe_kN G_JM G_LN, G = Fg⁻¹.
"""

from __future__ import annotations

import functools
import textwrap
from pathlib import Path
from types import ModuleType

import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from netdsl.codegen import cache
from netdsl.mechanics import laws

GROWTH_KINDS = ("line", "area", "volume", "transverse")


def growth_tensor(growth: str, theta: sp.Expr, n: sp.Matrix) -> tuple[sp.Matrix, sp.Expr]:
    """Symbolic growth tensor Fg (3x3) and its determinant Jg for `growth` in GROWTH_KINDS."""
    eye, nn = sp.eye(3), n * n.T
    if growth == "line":
        return eye + (theta - 1) * nn, theta
    if growth == "area":
        return sp.sqrt(theta) * eye + (1 - sp.sqrt(theta)) * nn, theta
    if growth == "volume":
        return theta * eye, theta**3
    if growth == "transverse":
        return theta * eye + (1 - theta) * nn, theta**2
    raise ValueError(f"unknown growth kind {growth!r}; expected one of {GROWTH_KINDS}")


def growth_inverse(growth: str, theta: sp.Expr, n: sp.Matrix) -> sp.Matrix:
    """Symbolic Fg⁻¹ for a unit n (closed form, checked against sympy's inverse in the tests)."""
    eye, nn = sp.eye(3), n * n.T
    if growth == "line":
        return eye + (1 / theta - 1) * nn
    if growth == "area":
        return eye / sp.sqrt(theta) + (1 - 1 / sp.sqrt(theta)) * nn
    if growth == "volume":
        return eye / theta
    if growth == "transverse":
        return eye / theta + (1 - 1 / theta) * nn
    raise ValueError(f"unknown growth kind {growth!r}; expected one of {GROWTH_KINDS}")


def elastic_energy(Fe: sp.Matrix, c1: sp.Expr, K: sp.Expr) -> sp.Expr:
    """Coupled neo-Hookean W(Fe) (MPa) of docs/theory.md §2.3."""
    I1 = (Fe.T * Fe).trace()
    lnJe = sp.log(Fe.det())
    return c1 * (I1 - 3) - 2 * c1 * lnJe + K / 2 * lnJe**2


@functools.lru_cache(maxsize=None)
def constitutive_expressions(growth: str = "line") -> dict:
    """Sympy expressions of the law for one growth kind.

    Keys: symbols "F" (3x3 Matrix), "theta", "n" (3x1), "c1", "K"; "Fg", "Jg", "Fg_inv",
    "Fe" (= F Fg⁻¹), "W" (in terms of Fe), "Psi" (= Jg W, in terms of F, θ, n),
    "P" (3x3 = ∂Psi/∂F), "sigma" (3x3 Cauchy). "A" is not expanded here (81 large entries);
    use `sympy.derive_by_array(P, F)` if needed — the compiled tangent is built by `compiled_law`.
    """
    F = sp.Matrix(3, 3, sp.symbols("F0:3(0:3)", real=True))
    theta = sp.Symbol("theta", positive=True)
    n = sp.Matrix(sp.symbols("n0:3", real=True))
    c1, K = sp.symbols("c1 K", positive=True)
    Fg, Jg = growth_tensor(growth, theta, n)
    Fg_inv = growth_inverse(growth, theta, n)
    Fe = F * Fg_inv
    W = elastic_energy(Fe, c1, K)
    Psi = Jg * W
    P = sp.Matrix(3, 3, lambda i, j: sp.diff(Psi, F[i, j]))
    sigma = P * F.T / F.det()
    return dict(F=F, theta=theta, n=n, c1=c1, K=K, Fg=Fg, Jg=Jg, Fg_inv=Fg_inv, Fe=Fe, W=W,
                Psi=Psi, P=P, sigma=sigma)


class _LawPrinter(PythonCodePrinter):
    """Python source: math.* functions, parameters as p_<name> locals, Step/Pos as the njit
    helpers of the generated module."""

    def __init__(self, params=()):
        super().__init__({"fully_qualified_modules": True})
        self._params = set(params)

    def _print_Symbol(self, expr):
        return f"p_{expr.name}" if expr.name in self._params else super()._print_Symbol(expr)

    def _print_special(self, expr):
        return f"{type(expr).__name__}({', '.join(self._print(a) for a in expr.args)})"

    _print_Step = _print_Pos = _print_special


def fibre_symbols() -> tuple[sp.Matrix, sp.Matrix]:
    """Symbols of the two fibre directions a, b (3x1 each) in the generated kernels."""
    return (sp.Matrix(sp.symbols("fa0:3", real=True)), sp.Matrix(sp.symbols("fb0:3", real=True)))


def invariants(Fe: sp.Matrix, a: sp.Matrix, b: sp.Matrix) -> dict:
    """The invariants of laws.INVARIANTS (I1, I2, J, I4, I5, I6, I7, I8 of Ce = FeᵀFe and the
    isochoric I1bar, ...) as sympy expressions of Fe, a, b."""
    C = Fe.T * Fe
    C2 = C * C
    I1 = C.trace()
    J = Fe.det()
    inv = {"I1": I1, "I2": (I1**2 - C2.trace()) / 2, "J": J, "I4": (a.T * C * a)[0],
           "I5": (a.T * C2 * a)[0], "I6": (b.T * C * b)[0], "I7": (b.T * C2 * b)[0],
           "I8": (a.T * C * b)[0]}
    for name, (power, of) in laws.ISOCHORIC_OF.items():
        inv[name] = J**sp.Rational(round(3 * power), 3) * inv[of]
    return inv


def law_energy(law: laws.Law, Fe: sp.Matrix, a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    """W(Fe; a, b) = energy + volumetric of a law (parameters as the symbols of
    `laws.symbols`)."""
    W = law.total_expression
    inv, _ = laws.symbols(law.params)
    used = {n: e for n, e in invariants(Fe, a, b).items() if inv[n] in W.free_symbols}
    return W.xreplace({inv[n]: e for n, e in used.items()})


def _elastic_derivatives(law: laws.Law):
    """∂W/∂Fe (3x3) and ∂²W/∂Fe∂Fe (9x9, row iM, column kN) in Fe symbols."""
    Fe = sp.Matrix(3, 3, sp.symbols("E0:3(0:3)", real=True))
    a, b = fibre_symbols()
    W = law_energy(law, Fe, a, b)
    flat = list(Fe)
    dW = [sp.diff(W, x) for x in flat]
    d2W = [[sp.diff(d, x) for x in flat] for d in dW]
    return Fe, a, b, dW, d2W


def _emit(name: str, args: list[str], inputs: list[tuple[str, sp.Symbol]], outputs: dict,
          printer: PythonCodePrinter | None = None) -> str:
    """Python source of `def name(*args)` computing `outputs` {target string: expr} after cse."""
    printer = printer or PythonCodePrinter({"fully_qualified_modules": True})   # math.log etc.
    targets, exprs = list(outputs), list(outputs.values())
    subs, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"))
    lines = [f"{printer.doprint(sym)} = {src}" for src, sym in inputs]
    lines += [f"{s} = {printer.doprint(e)}" for s, e in subs]
    lines += [f"{t} = {printer.doprint(e)}" for t, e in zip(targets, reduced)]
    return f"def {name}({', '.join(args)}):\n" + textwrap.indent("\n".join(lines), "    ") + "\n"


def _generate_law_source(law: laws.Law) -> str:
    """Derive ∂W/∂Fe, ∂²W/∂Fe² with sympy, compose with ∂Fe/∂F = δ G, cse, print."""
    Fe, a, b, dW, d2W = _elastic_derivatives(law)
    _, par = laws.symbols(law.params)
    printer = _LawPrinter(law.params)
    F = sp.Matrix(3, 3, sp.symbols("F0:3(0:3)", real=True))
    G = sp.Matrix(3, 3, sp.symbols("G0:3(0:3)", real=True))
    Jg = sp.Symbol("Jg", positive=True)
    fe_of_f = F * G                      # Fe = F Fg⁻¹ ; ∂Fe_iM/∂F_kL = δ_ik G_LM
    dfe = [[sp.diff(fe_of_f[m], F[l]) for l in range(9)] for m in range(9)]
    inputs = [(f"F[{i}, {j}]", F[i, j]) for i in range(3) for j in range(3)]
    inputs += [(f"G[{i}, {j}]", G[i, j]) for i in range(3) for j in range(3)]
    inputs += [(f"p[{k}]", par[n]) for k, n in enumerate(law.params)]
    inputs += [(f"a[{i}]", a[i]) for i in range(3)] + [(f"b[{i}]", b[i]) for i in range(3)]
    fe_inputs = [(printer_src, Fe[m]) for m, printer_src in
                 enumerate(PythonCodePrinter().doprint(e) for e in fe_of_f)]
    P = {}
    A = {}
    for k in range(9):                   # a = iJ, b = kL (row-major flattening of F)
        P[f"P[{k // 3}, {k % 3}]"] = Jg * sum(dW[m] * dfe[m][k] for m in range(9))
    for r in range(9):
        for c in range(9):
            A[f"A[{r // 3}, {r % 3}, {c // 3}, {c % 3}]"] = Jg * sum(
                d2W[m][q] * dfe[m][r] * dfe[q][c]
                for m in range(9) for q in range(9) if dfe[m][r] != 0 and dfe[q][c] != 0)
    args = ["F", "G", "Jg", "p", "a", "b", "P", "A"]
    src = _emit("stress_tangent", args, inputs + fe_inputs, {**P, **A}, printer)
    src += "\n" + _emit("stress", args[:-1], inputs + fe_inputs, P, printer)
    energy = {"W[0]": Jg * law_energy(law, Fe, a, b)}
    src += "\n" + _emit("energy", ["F", "G", "Jg", "p", "a", "b", "W"], inputs + fe_inputs,
                        energy, printer)
    theta = sp.Symbol("theta", positive=True)
    n = sp.Matrix(sp.symbols("n0:3", real=True))
    a0, b0 = (sp.Matrix(sp.symbols(f"{v}0:3", real=True)) for v in ("a0_", "b0_"))
    vectors = [(f"{name}[{i}]", v[i]) for name, v in (("n", n), ("a0", a0), ("b0", b0))
               for i in range(3)]
    for kind in GROWTH_KINDS:
        Fg, Jgk = growth_tensor(kind, theta, n)
        Gk = growth_inverse(kind, theta, n)
        outs = {f"G[{i}, {j}]": Gk[i, j] for i in range(3) for j in range(3)}
        outs["Jg"] = Jgk
        outs.update({f"a[{i}]": e for i, e in enumerate(Fg * a0)})
        outs.update({f"b[{i}]": e for i, e in enumerate(Fg * b0)})
        body = _emit(f"growth_{kind}", ["theta", "n", "a0", "b0", "G", "a", "b"], vectors, outs)
        src += "\n" + body.rstrip("\n") + "\n    _unit(a)\n    _unit(b)\n    return Jg\n"
    return src


LAW_FUNCTIONS = ("stress_tangent", "stress", "energy") + tuple(f"growth_{k}" for k in GROWTH_KINDS)
_HELPERS = '''
@numba.njit(cache=True)
def Step(x):
    return 1.0 if x > 0.0 else 0.0


@numba.njit(cache=True)
def Pos(x):
    return x if x > 0.0 else 0.0


@numba.njit(cache=True)
def _unit(v):
    """Scale v[3] to unit length in place (a zero vector, no fibre family, stays zero)."""
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if norm > 0.0:
        for i in range(3):
            v[i] /= norm
'''


def _law_module_source(law: laws.Law) -> str:
    """Module text: imports, the generated law functions, each wrapped by numba.njit(cache=True)."""
    wraps = "\n".join(f"{name} = numba.njit(cache=True)({name})" for name in LAW_FUNCTIONS)
    imports = "import math\n\nimport numba\nimport numpy as np\n"
    header = (f'"""Law {law.model!r}: W = {law.energy}'
              + (f' + {law.volumetric}' if law.volumetric else '') + ' (printed by netdsl)."""\n')
    return f"{header}{imports}{_HELPERS}\n{_generate_law_source(law)}\n{wraps}\n"


DEFAULT_LAW = laws.neo_hookean()


@functools.lru_cache(maxsize=None)
def _law_module(source: str, model: str, energy: str, params: tuple, volumetric: str
                ) -> ModuleType:
    law = laws.Law(model, energy, params, (0.0,) * len(params), volumetric)
    key = cache.text_key(Path(__file__).read_text(), Path(laws.__file__).read_text(),
                         source, sp.__version__)
    return cache.load_module(lambda: _law_module_source(law), "netdsl_law", key=key)


def law_module(law: laws.Law | None = None) -> ModuleType:
    """The generated module of one law's kernels (LAW_FUNCTIONS) from the code cache, keyed by
    the law's text, the text of this file and of laws.py and the sympy version, so the
    generation runs once per key (default: the neo-Hookean law)."""
    law = law or DEFAULT_LAW
    return _law_module(law.source, law.model, law.energy, law.params, law.volumetric)


def compiled_law(law: laws.Law | None = None) -> dict:
    """Numba kernels printed from sympy (compiled on first call, cached on disk). float64 arrays.

    stress_tangent(F[3,3], G[3,3], Jg, p[np], a[3], b[3], P[3,3] out, A[3,3,3,3] out):
    P = ∂Ψ/∂F, A = ∂P/∂F, p the law's parameter values (law.params order), a, b the unit
    fibre directions of the intermediate configuration. stress(F, G, Jg, p, a, b, P out).
    energy(F, G, Jg, p, a, b, W[1] out): Ψ.
    growth_<kind>(theta, n[3], a0[3], b0[3], G[3,3] out, a[3] out, b[3] out) -> Jg: fills
    G = Fg⁻¹ and the grown fibre directions a = Fg a0/|Fg a0|, b = Fg b0/|Fg b0| (a zero a0
    or b0, no family, gives zero), returns det Fg.
    """
    module = law_module(law)
    return {name: getattr(module, name) for name in LAW_FUNCTIONS}


def law_stress(law: laws.Law, F, a0=(1.0, 0.0, 0.0), b0=(0.0, 1.0, 0.0), *, theta=1.0,
               n=(0.0, 0.0, 1.0), growth="line", params=None):
    """P (3x3, MPa) and A (3x3x3x3, MPa) of `law` at one point (parameters: law.values) for
    the reference fibre directions a0, b0 (unit; turned by Fg as in the kernels)."""
    k = compiled_law(law)
    G, a, b = np.empty((3, 3)), np.empty(3), np.empty(3)
    Jg = k[f"growth_{growth}"](float(theta), np.asarray(n, float), np.asarray(a0, float),
                               np.asarray(b0, float), G, a, b)
    p = np.asarray(law.values if params is None else params, float)
    P, A = np.empty((3, 3)), np.empty((3, 3, 3, 3))
    k["stress_tangent"](np.asarray(F, float), G, Jg, p, a, b, P, A)
    return P, A


def first_piola(F: np.ndarray, theta: float, n, growth: str, c1: float, K: float):
    """P (3x3, MPa) and A (3x3x3x3, MPa) of the neo-Hookean law at one point."""
    return law_stress(DEFAULT_LAW, F, theta=theta, n=n, growth=growth, params=(c1, K))


def cauchy(F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """σ = P Fᵀ / J (3x3, MPa) from F and P at one point."""
    return P @ F.T / np.linalg.det(F)


@functools.lru_cache(maxsize=None)
def _volumetric_numpy(volumetric: str, params: tuple):
    law = laws.Law("energy", "0", params, (0.0,) * len(params), volumetric)
    inv, par = laws.symbols(params)
    U = law.volumetric_expression
    derivatives = [U, sp.diff(U, inv["J"]), sp.diff(U, inv["J"], 2)]
    return sp.lambdify([inv["J"], [par[n] for n in params]], derivatives, "numpy")


def volumetric_derivatives(law: laws.Law, J, params=None) -> np.ndarray:
    """[3, n] values U, U', U'' (MPa) of the law's volumetric energy at the dilatations J [n]
    (parameters: law.values, in law.params order); zero for a law without one."""
    J = np.asarray(J, float)
    if not law.volumetric:
        return np.zeros((3, *J.shape))
    f = _volumetric_numpy(law.volumetric, law.params)
    values = f(J, list(law.values if params is None else params))
    return np.array([np.broadcast_to(np.asarray(v, float), J.shape) for v in values])
