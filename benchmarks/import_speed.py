"""Import speed of the model formats (issue 12); prints a table.

    .venv/bin/python benchmarks/import_speed.py [--report [FILE.md]]   (docs/reports/import.md)

Builds a 140-species / 200-rule Netflux workbook (openpyxl) and a 100-species SBML model
(libsbml: 100 mass-action and 50 Michaelis-Menten reactions), then times, after the libraries
are imported (the first, untimed, round imports and warms them):
- "convert": reading the file and writing the `.net` text;
- "load_model": convert + parse into a Network (what every command does);
- "to_ode_system": + deriving the symbolic right-hand sides;
and the well-mixed 100-year simulation (output every year) after JIT (kernels compiled and
cached, drivers warmed by a first run). Targets: import under 1 s, simulation under 50 ms.
Times are the best of 3 repeats.
"""

from __future__ import annotations

import random
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from report import run_and_report

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def netflux_workbook(path: Path, n_species: int = 140, n_rules: int = 200, seed: int = 1):
    import openpyxl
    rng = random.Random(seed)
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    ws = wb.create_sheet("species")
    ws.append(["species"])
    ws.append(["module", "ID", "name", "Yinit", "Ymax", "tau"])
    ids = [f"S{i}" for i in range(n_species)]
    for sid in ids:
        ws.append(["", sid, sid, 0, 1, rng.choice([0.5, 1, 2, 5])])
    ws = wb.create_sheet("reactions")
    ws.append(["reactions"])
    ws.append(["module", "ID", "Rule", "Weight", "n", "EC50"])
    for r in range(n_rules):
        target = ids[rng.randrange(1, n_species)]
        kind = rng.random()
        if r < 5:
            rule = f"=> {ids[r]}"
        elif kind < 0.5:
            rule = f"{rng.choice(ids)} => {target}"
        elif kind < 0.7:
            rule = f"!{rng.choice(ids)} => {target}"
        else:
            k = rng.choice([2, 3])
            lits = [("!" if rng.random() < 0.3 else "") + s for s in rng.sample(ids, k)]
            rule = " & ".join(lits) + f" => {target}"
        cell = ws.cell(row=ws.max_row + 1, column=2, value=f"r{r}")
        row = cell.row
        ws.cell(row=row, column=3, value=rule).data_type = "s"
        ws.cell(row=row, column=4, value=rng.choice([1, 1, 0.9, 0.75]))
        ws.cell(row=row, column=5, value=1.4)
        ws.cell(row=row, column=6, value=0.5)
    wb.save(path)


def sbml_model(path: Path, n_species: int = 100, seed: int = 2):
    import libsbml
    rng = random.Random(seed)
    doc = libsbml.SBMLDocument(3, 2)
    m = doc.createModel()
    m.setId("bench")
    c = m.createCompartment()
    c.setId("cell"), c.setSize(1.0), c.setConstant(True)
    ids = [f"X{i}" for i in range(n_species)]
    for i, sid in enumerate(ids):
        s = m.createSpecies()
        s.setId(sid), s.setCompartment("cell"), s.setInitialConcentration(1.0 if i < 10 else 0)
        s.setHasOnlySubstanceUnits(False), s.setBoundaryCondition(False), s.setConstant(False)

    def param(pid, value):
        p = m.createParameter()
        p.setId(pid), p.setValue(value), p.setConstant(True)

    def reaction(rid, reactants, products, formula):
        r = m.createReaction()
        r.setId(rid), r.setReversible(False)
        for sid in reactants:
            ref = r.createReactant()
            ref.setSpecies(sid), ref.setStoichiometry(1), ref.setConstant(True)
        for sid in products:
            ref = r.createProduct()
            ref.setSpecies(sid), ref.setStoichiometry(1), ref.setConstant(True)
        r.createKineticLaw().setMath(libsbml.parseL3Formula(formula))

    for i in range(n_species):
        a, b = ids[i], ids[(i + 1) % n_species]
        param(f"k{i}", rng.uniform(0.1, 1.0))
        reaction(f"R{i}", [a], [b], f"cell*k{i}*{a}")
    for j in range(n_species // 2):
        s, p = rng.sample(ids, 2)
        e = rng.choice(ids)
        param(f"V{j}", rng.uniform(0.1, 1)), param(f"K{j}", rng.uniform(0.1, 1))
        reaction(f"M{j}", [s], [p], f"cell*V{j}*{e}*{s}/(K{j} + {s})")
    path.write_text(libsbml.writeSBMLToString(doc))


def best(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    from netdsl.chemistry.wellmixed import simulate_well_mixed
    from netdsl.codegen import compile_system
    from netdsl.formats import convert, load_model

    warnings.simplefilter("ignore")
    folder = Path(tempfile.mkdtemp(prefix="netdsl-import-bench-"))
    files = {"Netflux 140 species / 200 rules": folder / "netflux.xlsx",
             "SBML 100 species / 150 reactions": folder / "model.xml"}
    netflux_workbook(files["Netflux 140 species / 200 rules"])
    sbml_model(files["SBML 100 species / 150 reactions"])
    rows = []
    for label, path in files.items():
        load_model(path).to_ode_system()                       # imports and warms the libraries
        t_convert, _ = best(lambda: convert(path))
        t_load, network = best(lambda: load_model(path))
        t_system, system = best(lambda: load_model(path).to_ode_system())
        compiled = compile_system(system)                       # JIT (or cache load)
        c0, row = np.array(system.initial, float), system.input_row({})
        p = np.array(system.param_values)
        simulate_well_mixed(compiled, c0, row, p, 100.0, 1.0)   # drivers JIT
        t_sim, _ = best(lambda: simulate_well_mixed(compiled, c0, row, p, 100.0, 1.0), 5)
        rows.append((label, len(system.states), t_convert, t_load, t_system, t_sim))
    print(f"{'model':34s} {'states':>6s} {'convert':>9s} {'load_model':>11s} "
          f"{'+ to_ode_system':>16s} {'100 y sim':>10s}")
    for label, ns, a, b, c, d in rows:
        print(f"{label:34s} {ns:6d} {a * 1e3:7.0f} ms {b * 1e3:9.0f} ms {c * 1e3:14.0f} ms "
              f"{d * 1e3:7.1f} ms")
    print("targets: import (load_model) < 1000 ms, well-mixed 100-year simulation < 50 ms")


if __name__ == "__main__":
    run_and_report(main, "import", "Import speed of the model formats")
