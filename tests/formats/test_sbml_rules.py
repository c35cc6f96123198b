"""SBML models whose rules do the work: an oscillator with Hill repression in assignment rules
(amounts only, its own time units), and species set by assignment rules (a total, a boundary
species driven by a rule), each against libroadrunner on the same file; the SBML export of a
shipped model read back and run like the model itself."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from netdsl.api import load_model as load_api_model
from netdsl.cli import main
from netdsl.formats import convert, load_model
from tests.formats.conftest import (antimony_sbml, assert_close_to_peak, run_netdsl,
                                    run_roadrunner)

MODELS = Path(__file__).resolve().parents[2] / "models"

# the repressilator as BioModels writes it: rates and Hill terms are assignment rules on
# parameters with a parameter exponent n, species are amounts, time is in minutes
REPRESSILATOR = """
model repressilator
  unit minute = 60 second
  unit time_unit = minute
  compartment cell = 1;
  substanceOnly species PX in cell = 0, PY in cell = 0, PZ in cell = 0;
  substanceOnly species X in cell = 0, Y in cell = 20, Z in cell = 0;
  tau_mRNA = 2; tau_prot = 10; eff = 20; n = 2; KM = 40; ps_a = 0.5; ps_0 = 0.0005;
  t_ave := tau_mRNA/ln(2);
  kd_mRNA := ln(2)/tau_mRNA;
  kd_prot := ln(2)/tau_prot;
  k_tl := eff/t_ave;
  a_tr := (ps_a - ps_0)*60;
  a0_tr := ps_0*60;
  fX := KM^n/(KM^n + PZ^n);
  fY := KM^n/(KM^n + PX^n);
  fZ := KM^n/(KM^n + PY^n);
  R1: PX -> ; kd_prot*PX;
  R2: PY -> ; kd_prot*PY;
  R3: PZ -> ; kd_prot*PZ;
  R4: X -> ; kd_mRNA*X;
  R5: Y -> ; kd_mRNA*Y;
  R6: Z -> ; kd_mRNA*Z;
  R7: X -> X + PX; k_tl*X;
  R8: Y -> Y + PY; k_tl*Y;
  R9: Z -> Z + PZ; k_tl*Z;
  R10: -> X; a0_tr + a_tr*fX;
  R11: -> Y; a0_tr + a_tr*fY;
  R12: -> Z; a0_tr + a_tr*fZ;
end
"""

# a phosphorylation cycle with its total KT and a boundary species S set by rules that read
# solved species (both derived, and both species columns in roadrunner's output)
TOTALS = """
model totals
  compartment cell = 2;
  species K in cell = 1, KP in cell = 0, KPP in cell = 0;
  species KT in cell, $S in cell;
  KT := K + KP + KPP;
  S := 1 + 3*KPP;
  k1 = 0.8; k2 = 0.3; k3 = 0.5;
  R1: K -> KP; cell*k1*K*S;
  R2: KP -> KPP; cell*k2*KP;
  R3: KPP -> K; cell*k3*KPP;
end
"""


# the total also reads a boundary species (an input, --set-able) and time
TOTALS_WITH_INPUTS = TOTALS.replace("species KT in cell, $S in cell;",
                                    "species KT in cell, $S in cell, $B in cell = 2;").replace(
    "KT := K + KP + KPP;", "KT := K + KP + KPP + B + 0.1*time;")


def _file(tmp_path, name, text):
    path = tmp_path / f"{name}.xml"
    path.write_text(antimony_sbml(text))
    return path


def test_repressilator_oscillates_like_roadrunner(tmp_path):
    path = _file(tmp_path, "repressilator", REPRESSILATOR)
    t, cols = run_netdsl(load_model(path), 300.0, 0.5)
    species = ["PX", "PY", "PZ", "X", "Y", "Z"]
    ref = run_roadrunner(path.read_text(), t, species)
    for name in species:
        assert_close_to_peak(cols[name], ref[name], name)
    late = cols["PX"][t > 100]
    assert late.max() - late.min() > 0.5 * late.max()     # still oscillating: not a decay


def test_repressilator_from_the_cli(tmp_path):
    path = _file(tmp_path, "repressilator", REPRESSILATOR)
    assert "# time is in the model's unit 'minute' = (60 second)^1" in convert(path)
    out = tmp_path / "run.csv"
    assert main(["simulate", str(path), "--t-end", "10", "--dt", "5", "--out", str(out)]) == 0
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    ref = run_roadrunner(path.read_text(), rows[:, 0], ["PX", "Y"])
    assert_close_to_peak(rows[:, 1], ref["PX"], "PX", tol=1e-5)   # the CLI's rtol is looser
    assert_close_to_peak(rows[:, 5], ref["Y"], "Y", tol=1e-5)


def test_assignment_rule_species_stay_output_columns(tmp_path):
    path = _file(tmp_path, "totals", TOTALS)
    assert "# output: KT, S" in convert(path)
    network = load_model(path)
    t, cols = run_netdsl(network, 10.0, 0.1)
    selections = {"K": "[K]", "KP": "[KP]", "KPP": "[KPP]", "KT": "[KT]", "S": "[S]"}
    ref = run_roadrunner(path.read_text(), t, list(selections.values()))
    for name, sel in selections.items():
        assert_close_to_peak(cols[name], ref[sel], name)
    assert np.allclose(cols["KT"], 1.0, atol=1e-9)             # the total is conserved
    assert cols["S"][-1] > 1.5                                  # S follows KPP


def test_assignment_rule_columns_in_csv_and_trajectory(tmp_path):
    path = _file(tmp_path, "totals", TOTALS)
    out = tmp_path / "run.csv"
    assert main(["simulate", str(path), "--t-end", "2", "--dt", "1", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "t,K,KP,KPP,KT,S"
    csv = np.loadtxt(out, delimiter=",", skiprows=1)
    run = load_api_model(path).simulate(2.0, 1.0)
    assert run.names == ("K", "KP", "KPP", "KT", "S")
    assert np.allclose(run.c, csv[:, 1:], rtol=1e-10, atol=1e-12)
    assert run.final()["KT"] == np.float64(run["K"][-1] + run["KP"][-1] + run["KPP"][-1])


def test_aneurysm_exported_to_sbml_runs_like_the_net_file(tmp_path, capsys):
    xml, a, b = tmp_path / "a.xml", tmp_path / "a.csv", tmp_path / "b.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["export", str(MODELS / "aneurysm.net"), "--to", "sbml", "-o", str(xml),
                     "--set", "Z=0"]) == 0
        assert main(["simulate", str(xml), "--t-end", "10", "--dt", "0.5", "--out", str(a)]) == 0
    assert main(["simulate", str(MODELS / "aneurysm.net"), "--t-end", "10", "--dt", "0.5",
                 "--set", "Z=0", "--out", str(b)]) == 0
    # the export writes the prescribed TGFb as a rule species: a column of the SBML run, as
    # roadrunner and COPASI show it
    assert a.read_text().splitlines()[0] == b.read_text().splitlines()[0] + ",TGFb"
    x, y = (np.loadtxt(p, delimiter=",", skiprows=1) for p in (a, b))
    assert x.shape == (21, 6) and y[-1, 1] > 0.4             # MAPK rises from 0
    for k in range(1, 5):
        assert_close_to_peak(x[:, k], y[:, k], f"column {k}", tol=1e-8)


def test_a_rule_species_reading_inputs_and_time(tmp_path):
    path = _file(tmp_path, "totals", TOTALS_WITH_INPUTS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # B is never produced or consumed
        network = load_model(path)
        t, cols = run_netdsl(network, 10.0, 0.5)
        ref = run_roadrunner(path.read_text(), t, ["[KT]", "[S]"])
        assert_close_to_peak(cols["KT"], ref["[KT]"], "KT")
        assert_close_to_peak(cols["S"], ref["[S]"], "S")
        run = load_api_model(path).simulate(10.0, 0.5, inputs={"B": 5.0})
    assert np.allclose(run["KT"], 1 + 5 + 0.1 * run.t, rtol=1e-9)


# a boundary species driven by a rule of parameters and time only: a prescribed input of the
# network that roadrunner and COPASI still report as a species column
DRIVEN = """
model driven
  compartment cell = 1;
  species A in cell = 0, $L in cell;
  L := L0*(1 + sin(w*time));
  L0 = 2; w = 0.5; kon = 0.3; koff = 0.2;
  R1: -> A; cell*kon*L;
  R2: A -> ; cell*koff*A;
end
"""


def test_a_boundary_species_driven_by_parameters_and_time_is_a_column(tmp_path):
    path = _file(tmp_path, "driven", DRIVEN)
    assert "# output: L" in convert(path)
    out = tmp_path / "run.csv"
    assert main(["simulate", str(path), "--t-end", "20", "--dt", "0.5", "--out", str(out)]) == 0
    assert out.read_text().splitlines()[0] == "t,A,L"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    t = table[:, 0]
    np.testing.assert_allclose(table[:, 2], 2 * (1 + np.sin(0.5 * t)), rtol=1e-10)
    ref = run_roadrunner(path.read_text(), t, ["[A]", "[L]"])
    assert_close_to_peak(table[:, 1], ref["[A]"], "A")
    assert_close_to_peak(table[:, 2], ref["[L]"], "L")
    run = load_api_model(path).simulate(20.0, 0.5)
    assert run.names == ("A", "L") and np.allclose(run["L"], table[:, 2], rtol=1e-12)
