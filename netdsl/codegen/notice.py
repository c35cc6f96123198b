"""One line on stderr when numba really compiles a generated module (not on a cache load).

``watch(module_name, text)`` registers a generated module; the first time numba compiles one of
its functions (a ``numba:compile`` event, which numba raises only on a cache miss) the line
``netdsl: compiling <text>...`` is printed, once per module in this process. ``join(name,
watched)`` makes another module share a watched module's line (the ODE drivers compile a
network's kernels into themselves: one line for both).
"""

from __future__ import annotations

import sys

_WATCHED: dict[str, tuple[str, str]] = {}     # module name -> (watched module, text)
_SAID: set[str] = set()                       # tokens announced in this process
_LISTENING = False


def _on_compile(dispatcher) -> None:
    """The start of one numba compile: announce it if it is a watched module's first."""
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", None)
    token, text = _WATCHED.get(module, (None, None))
    if token is not None and token not in _SAID:
        _SAID.add(token)
        print(f"netdsl: compiling {text}...", file=sys.stderr, flush=True)


def join(module_name: str, watched: str) -> None:
    """Let ``module_name`` share the line of the watched module ``watched``."""
    if watched in _WATCHED:
        _WATCHED[module_name] = _WATCHED[watched]


def watch(module_name: str, text: str) -> None:
    """Announce the first numba compile of a function of ``module_name`` (see module doc)."""
    global _LISTENING
    _WATCHED[module_name] = (module_name, text)
    if _LISTENING:
        return
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev):
            _on_compile(ev.data["dispatcher"])

        def on_end(self, ev):
            pass

    event.register("numba:compile", Listener())
    _LISTENING = True
