"""Netflux spreadsheets (`.xlsx`, read with openpyxl) -> `.net` text that reproduces Netflux.

Layout (as Netflux writes it): a sheet ``species`` with columns ID, Yinit, Ymax, tau and a sheet
``reactions`` with columns ID, Rule, Weight, n, EC50; the header row is found by its ``ID``
cell (row 1 or 2; Netflux's own files have a title row above it); without headers the Netflux
positions are used (columns B..F, data from row 3). Rules: ``A & !B => C``, ``A AND NOT B -> C``,
``=> A`` (an input), and ``|``/``OR`` between terms (each term is then its own rule).

Netflux semantics (Netflux2's generated ODEs), reproduced exactly:
  act(x) = W min(f(x), 1),  inhib(x) = W (1 - min(f(x), 1)),  f the normalized Hill function;
  an AND of k >= 2 inputs is prod(inputs, each with W) / W^(k-2) = W^2 prod(min(f,1) or
  1 - min(f,1)); rules of one target are OR-combined (x + y - x y);
  dy/dt = (Ymax OR - y)/tau.
netdsl writes a rule as ``A & !B => C [w = W^2, n = .., EC50 = ..]`` (W for one input), the
target's kH = Ymax/tau and a sink ``C -> @ 1/tau``. netdsl's NOT, max(1 - f, 0), equals
1 - min(f, 1). The cap min(f, 1) matters only when an activating input can exceed 1 (f(1) = 1);
that happens only if its Yinit or Ymax exceeds 1 or a rule into it has W > 1. For such inputs
the rule is written with the cap spelled out, ``=> C [w = W^2*min(hill(A, n, EC50), 1)*...]``
(OR-combined with the target's other rules like any rule).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import sympy as sp

from netdsl.errors import ModelError
from netdsl.formats.names import NameMap
from netdsl.formats.netfile import NetFile, expr_text
from netdsl.network.functions import check_hill_parameters

SPECIES_COLUMNS = ("ID", "Yinit", "Ymax", "tau")
REACTION_COLUMNS = ("ID", "Rule", "Weight", "n", "EC50")
DEFAULTS = {"Yinit": 0.0, "Ymax": 1.0, "tau": 1.0, "Weight": 1.0, "n": 1.4, "EC50": 0.5}
# Netflux positions (1-based columns) when a sheet has no header row
POSITIONS = {"species": {"ID": 2, "Name": 3, "Yinit": 4, "Ymax": 5, "tau": 6},
             "reactions": {"ID": 2, "Rule": 3, "Weight": 4, "n": 5, "EC50": 6}}
ALIASES = {"yinit": "Yinit", "y0": "Yinit", "ymax": "Ymax", "tau": "tau", "id": "ID",
           "rule": "Rule", "weight": "Weight", "w": "Weight", "n": "n", "ec50": "EC50",
           "name": "Name"}


def _err(file: str, where: str, message: str, hint: str | None = None) -> ModelError:
    return ModelError(f"{where}: {message}", file=file, hint=hint)


def _sheet(wb, name: str, file: str):
    for ws in wb.worksheets:
        if ws.title.strip().lower() == name:
            return ws
    raise _err(file, f"sheet '{name}'", "missing",
               hint=f"a Netflux workbook has the sheets 'species' and 'reactions' "
                    f"(found: {', '.join(ws.title for ws in wb.worksheets)})")


def _table(ws, kind: str, file: str, formula_ws=None) -> list[tuple[int, dict]]:
    """[(row number, {column: value})] of a sheet, located by its header row; a Rule cell
    that holds a formula (e.g. '=> A' typed into Excel) is read as its text."""
    rows = list(ws.iter_rows(values_only=True))
    if formula_ws is not None:
        texts = list(formula_ws.iter_rows(values_only=True))
        rows = [tuple(v if v is not None or i >= len(texts) or c >= len(texts[i]) or
                      not isinstance(texts[i][c], str) else texts[i][c]
                      for c, v in enumerate(row or ())) for i, row in enumerate(rows)]
    header_row, columns = None, None
    for r, row in enumerate(rows[:3], 1):
        found = {}
        for c, cell in enumerate(row or (), 1):
            if isinstance(cell, str) and cell.strip().lower() in ALIASES:
                found.setdefault(ALIASES[cell.strip().lower()], c)
        if "ID" in found and len(found) >= 2:
            header_row, columns = r, found
    wanted = SPECIES_COLUMNS if kind == "species" else REACTION_COLUMNS
    if columns is None:
        header_row, columns = 2, POSITIONS[kind]
    missing = [c for c in wanted if c not in columns]
    if missing:
        raise _err(file, f"sheet '{kind}', row {header_row}",
                   f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}",
                   hint=f"the {kind} sheet needs the columns {', '.join(wanted)}")
    table = []
    for r, row in enumerate(rows[header_row:], header_row + 1):
        row = row or ()
        values = {k: (row[c - 1] if c - 1 < len(row) else None) for k, c in columns.items()}
        key = values.get("ID") if kind == "species" else values.get("Rule")
        if key is None or (isinstance(key, str) and not key.strip()):
            continue
        table.append((r, values))
    return table


def _number(value, column: str, file: str, where: str, defaults: list[str]) -> float:
    if value is None or (isinstance(value, str) and not value.strip()):
        defaults.append(column)
        return DEFAULTS[column]
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise _err(file, where, f"{column} {value!r} is not a number") from None
    if not math.isfinite(number):
        raise _err(file, where, f"{column} {value!r} is not a finite number")
    return number


_ARROW = re.compile(r"=>|->")
_OR = re.compile(r"\|\||\||\bOR\b")
_AND = re.compile(r"&&|&|\bAND\b")
_NOT = re.compile(r"^(!|~|NOT\b)\s*")


def parse_rule(text: str) -> tuple[list[list[tuple[str, bool]]], str]:
    """'A & !B | C => D' -> ([[('A', False), ('B', True)], [('C', False)]], 'D')."""
    parts = _ARROW.split(text)
    if len(parts) != 2:
        raise ValueError("a rule has the form 'A & !B => C' (one '=>')")
    left, target = parts[0].strip(), parts[1].strip()
    if not target:
        raise ValueError("the rule has no target after '=>'")
    terms = []
    if left:
        for term in _OR.split(left):
            literals = []
            for lit in _AND.split(term):
                lit = lit.strip()
                negated = False
                while _NOT.match(lit):
                    lit = _NOT.sub("", lit, count=1).strip()
                    negated = not negated
                if not lit:
                    raise ValueError("an '&' or '|' needs an operand on both sides")
                literals.append((lit, negated))
            terms.append(literals)
    return terms, target


def _read_tables(file: str) -> tuple[list, list]:
    """The species and reactions tables of the workbook (see ``_table``)."""
    import openpyxl
    try:
        wb = openpyxl.load_workbook(file, read_only=True, data_only=True)
        # a rule typed as '=> A' may be stored as a formula: its text is the rule
        formulas = openpyxl.load_workbook(file, read_only=True, data_only=False)
    except Exception as err:  # noqa: BLE001 - openpyxl raises many types for a bad workbook
        raise ModelError(f"cannot read the Netflux workbook: {err}", file=file) from None
    species_table = _table(_sheet(wb, "species", file), "species", file)
    reaction_table = _table(_sheet(wb, "reactions", file), "reactions", file,
                            _sheet(formulas, "reactions", file))
    wb.close()
    formulas.close()
    return species_table, reaction_table


def _species(table, names: NameMap, file: str, defaults_used: list[str]) -> dict[str, dict]:
    """ID -> name, y0, ymax, tau (>0), label of each species row (checked)."""
    species: dict[str, dict] = {}
    for row, values in table:
        where = f"sheet 'species', row {row}"
        sid = str(values["ID"]).strip()
        if sid in species:
            raise _err(file, where, f"species '{sid}' is listed twice")
        y0, ymax, tau = (_number(values.get(c), c, file, where, defaults_used)
                         for c in ("Yinit", "Ymax", "tau"))
        if tau <= 0:
            raise _err(file, where, f"tau of '{sid}' must be > 0 (got {tau:g})")
        if y0 < 0 or ymax < 0:
            raise _err(file, where, f"Yinit and Ymax of '{sid}' must be >= 0")
        species[sid] = {"name": names.add(sid), "y0": y0, "ymax": ymax, "tau": tau,
                        "label": values.get("Name")}
    if not species:
        raise _err(file, "sheet 'species'", "no species")
    return species


def _rule(row: int, values: dict, species: dict, file: str, defaults_used: list[str]) -> dict:
    """One reactions row as row, id, text, terms, target, w, n, ec50 (checked)."""
    rid = values.get("ID")
    where = f"sheet 'reactions', row {row}" + (f" (reaction {rid})" if rid not in (None, "")
                                               else "")
    text = str(values["Rule"])
    try:
        terms, target = parse_rule(text)
    except ValueError as err:
        raise _err(file, where, f"rule {text!r}: {err}") from None
    for name in [target] + [lit for term in terms for lit, _ in term]:
        if name not in species:
            raise _err(file, where, f"rule {text!r} names '{name}', which is not "
                       "in the species sheet")
    w, n, ec50 = (_number(values.get(c), c, file, where, defaults_used)
                  for c in ("Weight", "n", "EC50"))
    if terms:
        reason = check_hill_parameters(n, ec50)
        if reason:
            raise _err(file, where, reason)
    if w < 0:
        raise _err(file, where, f"Weight must be >= 0 (got {w:g})")
    return {"row": row, "id": rid, "text": text, "terms": terms, "target": target,
            "w": w, "n": n, "ec50": ec50}


def _netfile(names: NameMap, file: str, species: dict, rules: list,
             defaults_used: list[str]) -> NetFile:
    """The NetFile with its description and the note on defaults taken."""
    net = NetFile(names, source=file, fmt="Netflux", description=[
        f"Netflux model '{Path(file).stem}': {len(species)} species, {len(rules)} reactions",
        "Netflux semantics: act = W min(f, 1), inhib = W (1 - min(f, 1)), an AND of k >= 2 "
        "inputs carries W^2,",
        "rules of a target are OR-combined, dy/dt = (Ymax OR - y)/tau: kH = Ymax/tau and a sink "
        "1/tau per species.",
        "Rules whose activating input can exceed 1 spell the cap min(hill(..), 1) out; the "
        "others use netdsl's logic rules."])
    if defaults_used:
        used = ", ".join(f"{c} = {DEFAULTS[c]:g}" for c in dict.fromkeys(defaults_used))
        net.notes.append(f"empty cells took Netflux's defaults ({used})")
    return net


def _write_species(net: NetFile, names: NameMap, species: dict) -> None:
    """Each species' time constant, kH = Ymax/tau and its decay at 1/tau."""
    for sid, s in species.items():
        tau = names.fresh(f"tau_{s['name']}")
        s["tau_name"] = tau
        net.param(tau, _num(s["tau"]), f"time constant of {sid}")
    for sid, s in species.items():
        kH = sp.Float(s["ymax"]) / sp.Symbol(s["tau_name"]) if s["ymax"] != 1 else \
            1 / sp.Symbol(s["tau_name"])
        comment = f"Ymax = {s['ymax']:g}"
        if s["label"] not in (None, "") and str(s["label"]).strip() != sid:
            comment += f"; {str(s['label']).strip()}"
        net.add_species(s["name"], init=_num(s["y0"]), kH=kH, comment=comment)
        net.reaction({s["name"]: 1}, {}, 1 / sp.Symbol(s["tau_name"]), comment=f"decay of {sid}")


def _write_rule(net: NetFile, r: dict, species: dict, above: set[str]) -> None:
    """One Netflux rule: a netdsl rule per OR term (W^2 for an AND), the cap written out when
    an activating input can exceed 1 (``above``)."""
    target = species[r["target"]]["name"]
    where = f"row {r['row']}" + (f", {r['id']}" if r["id"] not in (None, "") else "")
    if not r["terms"]:
        net.rule(f"=> {target} [w = {_fmt(r['w'])}]", f"{where}: {r['text']}")
        return
    for term in r["terms"]:
        w = float(f"{r['w'] ** 2:.15g}") if len(term) >= 2 else r["w"]   # no 0.64000..01
        if any(not neg and lit in above for lit, neg in term):
            factors = []
            for lit, neg in term:
                h = f"min(hill({species[lit]['name']}, {_fmt(r['n'])}, {_fmt(r['ec50'])}), 1)"
                factors.append(f"(1 - {h})" if neg else h)
            net.rule(f"=> {target} [w = {_fmt(w)}*{'*'.join(factors)}]",
                     f"{where}: {r['text']} (cap min(f, 1) written out: an input can "
                     "exceed 1)")
        else:
            logic = " & ".join(("!" if neg else "") + species[lit]["name"] for lit, neg in term)
            wnote = f" (W^2, W = {r['w']:g})" if len(term) >= 2 and r["w"] != 1 else ""
            net.rule(f"{logic} => {target} [w = {_fmt(w)}, n = {_fmt(r['n'])}, "
                     f"EC50 = {_fmt(r['ec50'])}]", f"{where}: {r['text']}{wnote}")


def netflux_to_net(path: str) -> str:
    """The `.net` text of the Netflux workbook at ``path``."""
    file = str(path)
    species_table, reaction_table = _read_tables(file)
    names = NameMap()
    defaults_used: list[str] = []
    species = _species(species_table, names, file, defaults_used)
    rules = [_rule(row, values, species, file, defaults_used) for row, values in reaction_table]
    # inputs that can exceed 1 (where Netflux's cap min(f, 1) binds)
    heavy = {t for t in species for r in rules if r["target"] == t and r["w"] > 1}
    above = {s for s, v in species.items() if v["y0"] > 1 or v["ymax"] > 1} | heavy
    net = _netfile(names, file, species, rules, defaults_used)
    _write_species(net, names, species)
    for r in rules:
        _write_rule(net, r, species, above)
    return net.text()


def _num(value: float):
    return sp.Integer(int(value)) if float(value).is_integer() else sp.Float(value)


def _fmt(value: float) -> str:
    return expr_text(_num(value))
