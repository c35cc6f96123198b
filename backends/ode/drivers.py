"""Per-network numba drivers: the template ``_drivers_src.py`` bound to one kernel module."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from netdsl.codegen import CompiledSystem
from netdsl.codegen import cache

_TEMPLATE = Path(__file__).with_name("_drivers_src.py")


def drivers(compiled: CompiledSystem) -> ModuleType:
    """The driver module (be_step, extrapolate) for ``compiled``, cached beside its kernels."""
    found = getattr(compiled, "_ode_drivers", None)
    if found is not None:
        return found
    template = _TEMPLATE.read_text()
    name = f"netdsl_ode_{cache.text_key(compiled.key, template)[:24]}"
    directory = compiled.path.parent
    if not cache.module_path(name, directory).exists():
        header = f"from {compiled.module_name} import rates, jacobian, prescribe\n"
        cache.write_module(name, header + template, directory)
    module = cache.import_module(name, directory)
    compiled._ode_drivers = module
    return module
