"""The one on-disk cache of generated code: ``load_module(source, tag) -> module``.

Every generated module (a network's numba kernels, its ODE drivers, the material law, the
scikit-fem element kernels, a network's UFL forms) is written once as ``<tag>_<key>.py`` under
the cache directory and imported from there as a top-level module of that name. The key (first
24 hex digits of a sha256) is the hash of the source text, or a hash the caller computes from
what determines the text, so that the text need not be generated again when the file exists
(a network's kernels are keyed by the system's structure, not its parameter values: a later
process, or a new parameter value, neither re-derives nor recompiles). numba kernels in these
modules use ``cache=True``, so numba stores their machine code beside the module
(``__pycache__``).

Environment variable ``NETDSL_CACHE``: the cache directory (default ``~/.cache/netdsl``). It is
safe to delete; it is shared by concurrent processes (files are written atomically).

Templates: a kernel module that calls generated kernels is a real module file (its text, read
as text, is never imported by itself) bound to the generated module by ``bind``, which prepends
``from <generated module> import <names>``. numba then compiles the generated kernels into the
template's functions and caches them (it cannot cache functions that take kernels as arguments).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType

import sympy as sp

from netdsl import __version__
from netdsl.network.odesystem import OdeSystem

KEY_DIGITS = 24     # hex digits of the sha256 in a module's name


def cache_dir(explicit: str | Path | None = None) -> Path:
    """The cache directory: ``explicit``, else ``$NETDSL_CACHE``, else ``~/.cache/netdsl``."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get("NETDSL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "netdsl"


def system_key(system: OdeSystem, printer_version: str) -> str:
    """sha256 hex digest of (netdsl version, srepr of the system's structure, printer).

    The structure is what the generated text depends on: the states, inputs and parameter
    symbols, the rates, the prescribed inputs and the name. Parameter values, diffusivities
    and initial values are not part of it (the kernels take p at run time), so a new value
    reuses the compiled module; values that change the structure (an overridden derived
    parameter, a mechanical input folded away at these values) change the rates and so the key.
    """
    fields = (system.states, system.inputs, system.params, system.rhs,
              tuple(system.prescribed.items()), system.name)
    text = "\n".join([__version__, sp.srepr(fields), printer_version])
    return hashlib.sha256(text.encode()).hexdigest()


def source_digest(*modules: ModuleType) -> str:
    """sha256 hex digest of the source files of ``modules`` (the code that generates a module
    is part of its key, so editing a printer never reuses a stale cached module)."""
    digest = hashlib.sha256()
    for module in modules:
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()


def text_key(*parts: str) -> str:
    """sha256 hex digest of text parts."""
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def bind(template: Path, module: ModuleType, names: Iterable[str]) -> str:
    """Text of the template module file with ``from <module> import <names>`` prepended."""
    return f"from {module.__name__} import {', '.join(names)}\n" + template.read_text()


def load_module(source: str | Callable[[], str], tag: str, *, key: str | None = None,
                depends: Iterable[Path] = (), directory: str | Path | None = None
                ) -> ModuleType:
    """Import the generated module ``<tag>_<key>.py``, writing it first if it is missing.

    source: the module text, or a function returning it (then ``key`` is required and the
    function runs only when the file is missing). key: defaults to the hash of the text.
    depends: files of installed njit modules the generated code calls; numba's cache checks
    only the generated file, so their text is part of the key. directory: default
    ``cache_dir()``. A module already imported under that name is returned as it is.
    """
    if key is None:
        key = text_key(source)
    key = text_key(key, *(Path(p).read_text() for p in depends)) if depends else key
    name = f"{tag}_{key[:KEY_DIGITS]}"
    path = cache_dir(directory) / f"{name}.py"
    if not path.exists():
        _write_atomically(path, source() if callable(source) else source)
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module          # numba's cache finds the module by name
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (safe against concurrent writers)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
