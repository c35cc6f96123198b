"""Forward sensitivities of a well-mixed network: dc/dθ along a trajectory and at a steady
state, for θ a chosen set of parameters and constant input columns.

    dS/dt = J(c) S + ∂f/∂θ,   S = dc/dθ [ns, nd]

J = ∂f/∂c and ∂f/∂θ come from the generated kernels (``jacobian``, ``d_params``,
``d_inputs``; docs/theory.md, calibration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from netdsl.codegen import CompiledSystem


@dataclass(frozen=True)
class Directions:
    """The columns of S: first d/d p[params[j]] (int [kp]), then d/d fields[inputs[j]] for
    input columns held constant in time (int [kf]); nd = kp + kf."""

    params: np.ndarray
    inputs: np.ndarray

    @property
    def size(self) -> int:
        return len(self.params) + len(self.inputs)


def integrate_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p, t_out,
                            directions: Directions, *, rtol: float = 1e-8,
                            atol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(c [nt, ns], S [nt, ns, nd]) at the increasing times t_out [nt] (year), from c0 [ns]
    and S0 [ns, nd] at t_out[0]. fields_row [nf] and p [np] as ``simulate_well_mixed``;
    a SolverError where the integration fails."""
    raise NotImplementedError("netdsl.chemistry.forward is being written")


def steady_state_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p,
                               directions: Directions, *, rtol: float = 1e-8,
                               atol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(c [ns], S [ns, nd]) at the steady state reached from c0 [ns] (S0 [ns, nd] its
    sensitivities), as PEtab's pre-equilibration; a SolverError naming the largest rate when
    no steady state is reached."""
    raise NotImplementedError("netdsl.chemistry.forward is being written")
