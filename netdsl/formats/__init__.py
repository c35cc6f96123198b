"""Model files in: every command that takes a model reads it through :func:`load_model`.

A model file is a netdsl `.net` file, or a file in another tool's format, detected from its
content and converted in memory to `.net` text (the same text `netdsl import` writes):
SBML and SBML-qual (XML; the qual namespace decides), Netflux spreadsheets (`.xlsx`) and
BioNetGen's generated networks (a `.net` with ``begin parameters``/``species``/``reactions``).
The returned Network carries ``display_names`` (netdsl name -> original id, from the file's
``# rename:`` lines) and ``outputs`` (extra output columns, from ``# output:`` lines).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from netdsl.errors import ModelError, ModelWarning
from netdsl.language.parser import BIONETGEN, parse_network
from netdsl.language.source import read_utf8
from netdsl.network.model import Network

QUAL_NS = "http://www.sbml.org/sbml/level3/version1/qual/version1"
FORMATS = ("net", "sbml", "sbml-qual", "netflux", "bionetgen")


def _read_head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(65536)
    except OSError as err:
        raise ModelError(f"cannot read model file: {err.strerror}", file=str(path)) from None


def detect_format(path: str | Path) -> str:
    """One of FORMATS, from the file's content (its extension only breaks ties)."""
    path = Path(path)
    head = _read_head(path)
    if head.startswith(b"PK\x03\x04") or path.suffix.lower() in (".xlsx", ".xlsm"):
        return "netflux"
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff").lstrip()
    if text.startswith("<"):
        if "<sbml" not in text:
            line, column = _root_element(head.decode("utf-8", errors="replace"))
            raise ModelError("an XML file that is not SBML (no <sbml> element)", file=str(path),
                             line=line, column=column,
                             hint="netdsl reads SBML and SBML-qual XML (and .net, Netflux "
                                  ".xlsx, BioNetGen .net)")
        return "sbml-qual" if QUAL_NS in text and "qualitativeSpecies" in _full_text(path) \
            else "sbml"
    if BIONETGEN.search(text):
        return "bionetgen"
    return "net"


def _root_element(text: str) -> tuple[int, int]:
    """(line, column) of the first element of XML text (after declarations and comments)."""
    m = re.search(r"<(?![?!])", re.sub(r"<!--.*?-->", lambda c: " " * len(c.group()), text,
                                      flags=re.DOTALL))
    at = m.start() if m else 0
    return text.count("\n", 0, at) + 1, at - (text.rfind("\n", 0, at) + 1) + 1


def _full_text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError as err:
        raise ModelError(f"cannot read model file: {err.strerror}", file=str(path)) from None


def convert(path: str | Path, fmt: str | None = None) -> str:
    """The `.net` text of the model file at `path` (`fmt` forces a format)."""
    path = Path(path)
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise ModelError(f"unknown format '{fmt}'", file=str(path),
                         hint="use one of: " + ", ".join(FORMATS[1:]))
    if not path.exists():
        raise ModelError("no such file", file=str(path))
    if fmt == "net":
        return read_utf8(path)
    from netdsl.formats.netfile import UnsupportedMath
    try:
        return _convert(path, fmt)
    except UnsupportedMath as err:
        raise ModelError(f"cannot write this model in the .net language: {err}",
                         file=str(path)) from None
    except (ModelError, KeyboardInterrupt):
        raise
    except Exception as err:  # noqa: BLE001 - an importer bug must not reach a user as a traceback
        raise ModelError(f"the {fmt} import failed ({type(err).__name__}: {err})",
                         file=str(path), hint="please report this file to netdsl") from None


def _convert(path: Path, fmt: str) -> str:
    if fmt == "sbml":
        from netdsl.formats.sbml import read_document, is_qual, sbml_to_net
        doc = read_document(str(path))
        if is_qual(doc):
            raise ModelError("this is an SBML-qual (logic) model", file=str(path),
                             hint="import it with --format sbml-qual")
        return sbml_to_net(str(path), doc)
    if fmt == "sbml-qual":
        from netdsl.formats.sbml_qual import qual_to_net
        return qual_to_net(str(path))
    if fmt == "netflux":
        from netdsl.formats.netflux import netflux_to_net
        return netflux_to_net(str(path))
    from netdsl.formats.bionetgen import bionetgen_to_net
    return bionetgen_to_net(str(path))


def _input_column(system, s, nt: int, t, x) -> np.ndarray | None:
    """Values [nt] of the input `s` an output column reads (time, an input of the system, or a
    reserved input the rates do not read: 0, J and theta 1); None when t or x is not given."""
    if s.name == "t":
        return None if t is None else np.asarray(t, dtype=float)
    if s in system.inputs:
        return None if x is None else np.full(nt, float(x[system.inputs.index(s)]))
    return np.full(nt, 1.0 if s.name in ("J", "theta") else 0.0)


def network_from_text(text: str, file: str, name: str | None = None) -> Network:
    """Parse `.net` text and attach its name map and extra output columns."""
    from netdsl.formats.names import read_directives
    network = parse_network(text, file=file, name=name)
    renames, outputs = read_directives(text)
    network.display_names = renames
    network.outputs = [o for o in outputs
                       if o in network.params or o in network.prescribed_species]
    return network


def load_model(path: str | Path, fmt: str | None = None) -> Network:
    """A model file as a Network: a netdsl `.net` file or an SBML, SBML-qual, Netflux or
    BioNetGen file converted in memory."""
    path = Path(path)
    fmt = fmt or detect_format(path)
    text = convert(path, fmt)
    # messages about the converted text give its lines: 'netdsl import FILE' shows that text
    label = str(path) if fmt == "net" else f"{path} (as .net)"
    return network_from_text(text, label, path.stem)


def output_columns(network: Network, system, c: np.ndarray, t: np.ndarray | None = None,
                   x: np.ndarray | None = None) -> tuple[list[str], np.ndarray]:
    """Column names (original ids where renamed) and values of a well-mixed run: the species
    c [nt, ns], then the derived columns (:func:`derived_columns`, which `t` and `x` serve)."""
    display = getattr(network, "display_names", {}) or {}
    names = [display.get(s.name, s.name) for s in system.states]
    names = [n if n != "t" else s.name for n, s in zip(names, system.states)]  # t is time
    extra, values = derived_columns(network, system, c, t, x)
    return names + [display.get(n, n) for n in extra], np.hstack([c, values])


def derived_columns(network: Network, system, c: np.ndarray, t: np.ndarray | None = None,
                    x: np.ndarray | None = None) -> tuple[list[str], np.ndarray]:
    """The network's extra outputs (BioNetGen groups, SBML species set by assignment rules:
    derived parameters and prescribed species named by ``# output:`` lines) on the states c [nt, ns]: (their netdsl
    names, values [nt, k]). A column that reads time or an input needs the times t [nt] and
    the run's input row x [nf] (``system.input_row(inputs)``); without them it is left out
    with a warning."""
    import sympy as sp
    outputs = getattr(network, "outputs", []) or []
    numbers = {sp.Symbol(p.name): sp.Float(v) for p, v in zip(system.params, system.param_values)}
    derived = {sp.Symbol(k): v for k, v in list(network.params.items()) +
               list(network.fields.items()) if sp.Symbol(k) not in numbers}
    derived.update(system.resolved_prescribed())
    columns, kept = [np.zeros((c.shape[0], 0))], []
    for out in outputs:
        expr = network.params.get(out, sp.Symbol(out))    # a parameter or a prescribed species
        for _ in range(len(derived) + 2):          # derived parameters and inputs, then numbers
            new = expr.xreplace(derived)
            if new == expr:
                break
            expr = new
        expr = expr.xreplace(numbers)
        values = {s: c[:, k] for k, s in enumerate(system.states)}
        values.update({s: _input_column(system, s, c.shape[0], t, x)
                       for s in expr.free_symbols - set(values)})
        missing = sorted(s.name for s, v in values.items() if v is None)
        if missing:
            warnings.warn(ModelWarning(f"output column '{out}' left out: its value needs "
                                       f"{', '.join(missing)}, which this command does not "
                                       "give the output"))
            continue
        kept.append(out)
        f = sp.lambdify(list(values), expr, "numpy")
        col = np.broadcast_to(np.asarray(f(*values.values()), dtype=float), (c.shape[0],))
        columns.append(col.reshape(-1, 1))
    return kept, np.hstack(columns)
