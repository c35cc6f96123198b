"""Per-network numba drivers: the template ``_drivers_src.py`` bound to one kernel module.

The driver module is ``cache.bind(_drivers_src.py, kernels, ("rates", "jacobian",
"prescribe"))`` loaded through the code cache beside the kernel module; the njit modules the
template imports are part of its key.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from netdsl.codegen import CompiledSystem
from netdsl.codegen import cache, notice

_HERE = Path(__file__).parent
_TEMPLATE = _HERE / "_drivers_src.py"
_KERNELS = ("rates", "jacobian", "prescribe")    # names the template takes from the kernels
_CALLED = (_HERE / "linalg.py", _HERE / "damping.py")  # installed njit modules it calls
_LOADED: dict[Path, ModuleType] = {}             # kernel module path -> its driver module


def drivers(compiled: CompiledSystem) -> ModuleType:
    """The driver module (be_step, trbdf2_step, extrapolate) for ``compiled``, cached beside
    its kernels."""
    if compiled.path not in _LOADED:
        module = cache.load_module(
            cache.bind(_TEMPLATE, compiled.kernels, _KERNELS), "netdsl_ode", depends=_CALLED,
            directory=compiled.path.parent)
        # one notice with the kernels: the drivers compile them in
        notice.join(module.__name__, compiled.kernels.__name__)
        _LOADED[compiled.path] = module
    return _LOADED[compiled.path]
