"""netdsl: reaction networks written as text, compiled to kernels, coupled to kinematic growth.

The Python API (:mod:`netdsl.api`) is available from the package itself and imported on first
use, so ``import netdsl`` stays cheap (no numpy, sympy or numba)::

    import netdsl
    model = netdsl.load_model("models/aneurysm.net")
    run = model.simulate(t_end=10, dt=0.1, inputs={"TGFb": 0.5})
    fitted = netdsl.fit("problem.yaml", starts=10, profile=True, out="fit")
"""

import os

# OpenMP threads (numba's element loops and MKL PARDISO share libgomp) sleep as soon as a
# parallel region ends instead of spinning, so the main thread keeps the other core. Set before
# libgomp loads; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

_API = ("load_model", "load_scene", "run_scene", "read_run", "Model", "Trajectory",
        "Equilibrium", "Scene", "Run", "load_objective", "fit", "FitResult")
_ERRORS = ("NetdslError", "ModelError", "SceneError", "SolverError")

__all__ = ["__version__", *_API, *_ERRORS]


def __getattr__(name: str):
    if name in _API:
        from netdsl import api
        return getattr(api, name)
    if name in _ERRORS:
        from netdsl import errors
        return getattr(errors, name)
    raise AttributeError(f"module 'netdsl' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | set(_ERRORS))
