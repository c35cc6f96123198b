"""Compile an OdeSystem into cached numba kernels: ``compile_system(system) -> CompiledSystem``."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import sympy as sp

from netdsl.codegen import cache, notice, numba_helpers, numba_printer, printing, tape
from netdsl.codegen import derive as derivation
from netdsl.codegen.numba_printer import PRINTER_VERSION, module_source
from netdsl.errors import NetdslError
from netdsl.network import functions
from netdsl.network.functions import Hill, check_hill_parameters
from netdsl.network.odesystem import OdeSystem

__all__ = ["CompiledSystem", "compile_system"]


class CompiledSystem:
    """Kernels of one system plus allocating wrappers.

    Raw kernels (write into ``out``): ``.kernels.rates/jacobian/d_inputs/d_params/prescribe``.
    Wrappers (allocate and return): ``.rates(c, fields, p=None)`` etc.; ``p=None`` means the
    default parameter values. c is [N, ns], fields [N, nf], p [np]; all float64.
    """

    #: warmup compiles the dense jacobian only up to this many states
    DENSE_WARMUP = 2000

    def __init__(self, system: OdeSystem, module: ModuleType, path: Path, key: str):
        self.system, self.kernels, self.path, self.key = system, module, path, key
        self.state_names: tuple[str, ...] = module.STATES
        self.input_names: tuple[str, ...] = module.INPUTS
        self.param_names: tuple[str, ...] = module.PARAMS
        self.prescribed_columns: tuple[int, ...] = module.PRESCRIBED_COLUMNS
        #: the parameter values of ``system`` (the module serves every value)
        self.p_default = np.array(system.param_values, dtype=np.float64)
        #: Jacobian pattern in CSR form: indptr int64 [ns + 1], indices int64 [nnz]
        self.jacobian_indptr = np.array(module.JAC_INDPTR, dtype=np.int64)
        self.jacobian_indices = np.array(module.JAC_INDICES, dtype=np.int64)
        #: numbers of states (columns of c), input columns (of fields), parameters (length of
        #: p) and structurally non-zero Jacobian entries
        self.ns, self.nf, self.np_ = (len(self.state_names), len(self.input_names),
                                      len(self.param_names))
        self.nnz = len(self.jacobian_indices)

    @property
    def sparsity(self) -> np.ndarray:
        """Structural non-zeros of the Jacobian, bool [ns, ns] (dense; see jacobian_indptr)."""
        return derivation.dense_pattern(self.jacobian_indptr, self.jacobian_indices)

    @property
    def source(self) -> str:
        """Text of the generated module (standalone: imports only math, numpy, numba)."""
        return self.path.read_text()

    def input_index(self, name: str) -> int:
        return self.input_names.index(name)

    def param_index(self, name: str) -> int:
        return self.param_names.index(name)

    def params(self, p=None) -> np.ndarray:
        """Parameter vector [np] (defaults when None), checked for valid Hill parameters."""
        p = self.p_default.copy() if p is None else np.ascontiguousarray(p, dtype=np.float64)
        if p.shape != (self.np_,):
            raise NetdslError(f"expected {self.np_} parameters {self.param_names}, got {p.shape}")
        self.check_params(p)
        return p

    def check_params(self, p: np.ndarray) -> None:
        """Raise NetdslError if some Hill term has an invalid (n, EC50) for these params."""
        values = {s: sp.Float(float(v)) for s, v in zip(self.system.params, p)}
        exprs = (*self.system.rhs, *self.system.prescribed.values())
        for h in set().union(*(e.atoms(Hill) for e in exprs)):
            n, ec50 = (a.xreplace(values) for a in h.args[1:])
            if n.is_Number and ec50.is_Number:
                why = check_hill_parameters(float(n), float(ec50))
                if why:
                    raise NetdslError(f"invalid Hill term {h}: {why}")

    def _evaluate(self, kernel, shape: tuple[int, ...], c, fields, p) -> np.ndarray:
        """Allocate out [N, *shape] and run one generated kernel into it."""
        c = np.ascontiguousarray(np.atleast_2d(c), dtype=np.float64)
        fields = np.ascontiguousarray(fields, dtype=np.float64).reshape(c.shape[0], self.nf)
        p = self.p_default if p is None else np.ascontiguousarray(p, dtype=np.float64)
        out = np.empty((c.shape[0], *shape))
        kernel(c, fields, p, out)
        return out

    def rates(self, c, fields, p=None) -> np.ndarray:
        """dc/dt [N, ns]."""
        return self._evaluate(self.kernels.rates, (self.ns,), c, fields, p)

    def jacobian(self, c, fields, p=None) -> np.ndarray:
        """d rates / d c [N, ns, ns]."""
        return self._evaluate(self.kernels.jacobian, (self.ns, self.ns), c, fields, p)

    def jacobian_values(self, c, fields, p=None) -> np.ndarray:
        """Non-zeros of d rates / d c [N, nnz], in the CSR order of jacobian_indptr/indices."""
        return self._evaluate(self.kernels.jacobian_values, (self.nnz,), c, fields, p)

    def jacobian_csr(self, c, fields, p=None):
        """d rates / d c of one point as a scipy.sparse CSR array [ns, ns]."""
        import scipy.sparse

        values = self.jacobian_values(c, fields, p)
        if values.shape[0] != 1:
            raise NetdslError(f"jacobian_csr takes one point, got {values.shape[0]}")
        return scipy.sparse.csr_array((values[0], self.jacobian_indices, self.jacobian_indptr),
                                      shape=(self.ns, self.ns))

    def d_inputs(self, c, fields, p=None) -> np.ndarray:
        """d rates / d fields [N, ns, nf] (total through prescribed columns)."""
        return self._evaluate(self.kernels.d_inputs, (self.ns, self.nf), c, fields, p)

    def d_params(self, c, fields, p=None) -> np.ndarray:
        """d rates / d p [N, ns, np]."""
        return self._evaluate(self.kernels.d_params, (self.ns, self.np_), c, fields, p)

    def prescribe(self, fields, p=None) -> np.ndarray:
        """Copy of fields [N, nf] with the prescribed columns filled."""
        fields = np.array(np.atleast_2d(fields), dtype=np.float64, order="C")
        p = self.p_default if p is None else np.ascontiguousarray(p, dtype=np.float64)
        self.kernels.prescribe(fields, p)
        return fields

    def warmup(self, progress: bool | None = None) -> None:
        """Call every kernel once on one point, forcing numba compilation (or cache load).

        The dense jacobian is left to its first use above DENSE_WARMUP states (one point is
        8 ns^2 bytes). progress (default: above DENSE_WARMUP states) reports on stderr.
        """
        from netdsl.codegen.printing import Progress

        c, f = np.zeros((1, self.ns)), np.zeros((1, self.nf))
        calls = [("prescribe", lambda: self.prescribe(f)), ("rates", lambda: self.rates(c, f)),
                 ("jacobian_values", lambda: self.jacobian_values(c, f)),
                 ("d_inputs", lambda: self.d_inputs(c, f)),
                 ("d_params", lambda: self.d_params(c, f))]
        if self.ns <= self.DENSE_WARMUP:
            calls.insert(2, ("jacobian", lambda: self.jacobian(c, f)))
        show = self.ns > self.DENSE_WARMUP if progress is None else progress
        report = Progress("numba compile or cache load (kernels)", len(calls)) if show else None
        for name, call in calls:
            call()
            if report is not None:
                report.advance()
                report.note(f"{name} ready ({report.count}/{len(calls)})")
        if report is not None:
            report.done()


def compile_system(system: OdeSystem, cache_dir: str | Path | None = None) -> CompiledSystem:
    """Derive, print and import the kernels of ``system`` through the code cache, keyed by the
    system's structure (not its parameter values, which the kernels take as ``p``), so a cached
    module is neither re-derived nor recompiled; cache_dir overrides ``cache.cache_dir()``. The
    first numba compile of the module says so on stderr (``netdsl.codegen.notice``)."""
    key = cache.system_key(system, PRINTER_VERSION + cache.source_digest(
        numba_printer, numba_helpers, tape, printing, derivation, functions))
    module = cache.load_module(lambda: module_source(system, derivation.derive(system)),
                               "netdsl_kernels", key=key, directory=cache_dir)
    notice.watch(module.__name__, f"kernels for {len(system.states)} species of network "
                                  f"{system.name!r} (once per network structure, then cached)")
    return CompiledSystem(system, module, Path(module.__file__), key)
