"""Per-network numba drivers: a template bound to one kernel module.

A driver module is a template (``_drivers_src.py``, ``_forward_src.py``) bound to the kernels
it names (``cache.bind``) and loaded through the code cache beside the kernel module; the njit
modules the template imports are part of its key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from netdsl.codegen import CompiledSystem
from netdsl.codegen import cache, notice

_HERE = Path(__file__).parent
_LOADED: dict[tuple[Path, Path], ModuleType] = {}   # (kernel module, template) -> driver module


@dataclass(frozen=True)
class Template:
    """A driver template: its file, the module name prefix, the kernel names it takes and the
    installed njit modules it calls (part of its cache key)."""

    path: Path
    name: str
    kernels: tuple[str, ...]
    calls: tuple[Path, ...]


#: be_step, trbdf2_step and extrapolate
ODE = Template(_HERE / "_drivers_src.py", "netdsl_ode", ("rates", "jacobian", "prescribe"),
               (_HERE / "linalg.py", _HERE / "damping.py", _HERE / "stepsize.py"))


def bound(compiled: CompiledSystem, template: Template) -> ModuleType:
    """The ``template`` bound to ``compiled``'s kernels, cached beside them."""
    key = (compiled.path, template.path)
    if key not in _LOADED:
        module = cache.load_module(
            cache.bind(template.path, compiled.kernels, template.kernels), template.name,
            depends=template.calls, directory=compiled.path.parent)
        # one notice with the kernels: the drivers compile them in
        notice.join(module.__name__, compiled.kernels.__name__)
        _LOADED[key] = module
    return _LOADED[key]


def drivers(compiled: CompiledSystem) -> ModuleType:
    """The driver module (be_step, trbdf2_step, extrapolate) for ``compiled``."""
    return bound(compiled, ODE)
