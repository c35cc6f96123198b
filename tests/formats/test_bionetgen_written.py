"""A network in the layout BioNetGen 2 writes (informational blocks, continued lines,
functions, and a parameter, a group and a function sharing names) against the same reactions
written in Antimony and run by libroadrunner."""

from __future__ import annotations

from csv import reader

import pytest

from netdsl.cli import main
from netdsl.formats import convert, load_model
from tests.formats.conftest import (antimony_sbml, assert_close_to_peak, run_netdsl,
                                    run_roadrunner)

# L_tot and R_tot are parameters (the initial amounts) and groups (the totals); kphos is a
# parameter and a function: a species' amount reads the parameter, a rate field the function,
# a function body the group (and, for kphos, the parameter: there is no group kphos)
NETWORK = """\
# Created by BioNetGen 2.9.3
substanceUnits("Number");
begin model
begin parameters
    1 L_tot                 100  # Constant
    2 R_tot                 50  # Constant
    3 ATP0                  2  # Constant
    4 kp1                   0.002  # Constant
    5 km1                   0.1  # Constant
    6 kphos                 0.4  # Constant
    7 K_atp                 1.5  # Constant
    8 kdp_max               0.8  # Constant
    9 K_act                 0.3  # Constant
   10 kdp                   0.05  # Constant
   11 ksyn_L                \\
                            L_tot*kdeg  # ConstantExpression
   12 kdeg                  0.02  # Constant
end parameters
begin molecule types
    1 L(r)
    2 R(l,Y~U~P)
    3 ATP()
end molecule types
begin observables
    1 Molecules L_tot L()
    2 Molecules R_tot R()
    3 Molecules Rp R(Y~P)
end observables
begin functions
    1 R_act() Rp/R_tot
    2 k_dephos() \\
        kdp_max/(1 + \\
        (R_act()/K_act)^2)
    3 kphos() kphos*ATP0/(ATP0 + K_atp)
end functions
begin species
    1 L(r)                     L_tot
    2 R(l,Y~U)                 R_tot
    3 L(r!1).R(l!1,Y~U)        0
    4 L(r!1).R(l!1,Y~P)        0
    5 R(l,Y~P)                 0
    6 $ATP()                   ATP0
end species
begin reaction rules
  Rule1: \\
  L(r) + R(l) <-> L(r!1).R(l!1)  kp1, km1
  # Bind(0.1,0.2)
  # Reverse
  Rule2: \\
  L(r!1).R(l!1,Y~U) + ATP() -> L(r!1).R(l!1,Y~P) + ATP()  kphos
  Rule3: L(r!1).R(l!1,Y~P) -> L(r!1).R(l!1,Y~U)  k_dephos
  Rule4: R(l,Y~P) -> R(l,Y~U)  kdp
  Rule5: 0 -> L(r)  ksyn_L
  Rule6: L(r) -> 0  kdeg
end reaction rules
begin reactions
    1 1,2 3 kp1 #Rule1
    2 3 1,2 km1 #Rule1r
    3 1,5 4 kp1 #Rule1
    4 4 1,5 km1 #Rule1r
    5 3,6 4,6 kphos #Rule2
    6 4 3 k_dephos #Rule3
    7 5 2 kdp #Rule4
    8 0 1 \\
      ksyn_L #Rule5
    9 1 0 kdeg #Rule6
end reactions
begin groups
    1 L_tot                1,3,4
    2 R_tot                2,3,4,5
    3 Rp                   4,5
end groups
end model
"""

REFERENCE = """
model reference
  L = L0; R = R0; LR = 0; LRp = 0; Rp = 0; $ATP = ATP0;
  L0 = 100; R0 = 50; ATP0 = 2; kp1 = 0.002; km1 = 0.1; kphos0 = 0.4; K_atp = 1.5;
  kdp_max = 0.8; K_act = 0.3; kdp = 0.05; kdeg = 0.02; ksyn_L = L0*kdeg;
  Ltotal := L + LR + LRp; Rtotal := R + LR + LRp + Rp; Rphos := LRp + Rp;
  R_act := Rphos/Rtotal;
  k_dephos := kdp_max/(1 + (R_act/K_act)^2);
  kphos := kphos0*ATP0/(ATP0 + K_atp);
  J1: L + R -> LR; kp1*L*R;
  J2: LR -> L + R; km1*LR;
  J3: L + Rp -> LRp; kp1*L*Rp;
  J4: LRp -> L + Rp; km1*LRp;
  J5: LR + ATP -> LRp + ATP; kphos*LR*ATP;
  J6: LRp -> LR; k_dephos*LRp;
  J7: Rp -> R; kdp*Rp;
  J8: -> L; ksyn_L;
  J9: L -> ; kdeg*L;
end
"""

COLUMNS = {"L(r)": "L", "R(l,Y~U)": "R", "L(r!1).R(l!1,Y~U)": "LR", "L(r!1).R(l!1,Y~P)": "LRp",
           "R(l,Y~P)": "Rp", "L_tot": "Ltotal", "R_tot": "Rtotal", "Rp": "Rphos"}


@pytest.fixture
def bng(tmp_path):
    path = tmp_path / "receptor.net"
    path.write_text(NETWORK)
    return path


def test_matches_the_same_reactions_in_roadrunner(bng):
    t, cols = run_netdsl(load_model(bng), 60.0, 0.5)
    ref = run_roadrunner(antimony_sbml(REFERENCE), t, list(COLUMNS.values()))
    for name, sel in COLUMNS.items():
        assert_close_to_peak(cols[name], ref[sel], name)
    assert cols["L(r!1).R(l!1,Y~P)"][-1] > 1.0          # phosphorylation happened
    assert cols["L_tot"][0] == 100 and cols["R_tot"][-1] == pytest.approx(50, rel=1e-9)


def test_names_resolve_by_where_they_stand(bng):
    text = convert(bng)
    assert "blocks not needed for the network were skipped: molecule types, observables, " \
           "reaction rules" in text
    assert "species L_r [init = L_tot" in text          # the parameter, not the group
    assert "param L_tot_2 = L_r + L_r_1_R_l_1_Y_P + L_r_1_R_l_1_Y_U" in text   # the group
    assert "# rename: L_tot_2 <- L_tot" in text and "# output: L_tot_2, R_tot_2, Rp" in text
    assert "param R_act = Rp/R_tot_2" in text           # a function body reads the group
    assert "param kphos_2 = ATP0*kphos/(ATP0 + K_atp)" in text   # ... and the parameter
    assert "param ksyn_L = L_tot*kdeg" in text          # a continued parameter line
    assert "'L_tot' names a parameter and a group" in text


def test_cli_columns_and_set_reach_the_parameter(bng, tmp_path):
    csv = tmp_path / "run.csv"
    assert main(["simulate", str(bng), "--t-end", "1", "--dt", "1", "--set", "L_tot=40",
                 "--out", str(csv)]) == 0
    header, first, _ = list(reader(csv.read_text().splitlines()))   # quoted: names hold ','
    assert header == ["t", "L(r)", "R(l,Y~U)", "L(r!1).R(l!1,Y~U)", "L(r!1).R(l!1,Y~P)",
                      "R(l,Y~P)", "L_tot", "R_tot", "Rp"]
    row = dict(zip(header, map(float, first)))
    assert row["L(r)"] == 40 and row["L_tot"] == 40 and row["R_tot"] == 50
    imported, again = tmp_path / "receptor_netdsl.net", tmp_path / "again.csv"
    assert main(["import", str(bng), "-o", str(imported)]) == 0
    assert main(["simulate", str(imported), "--t-end", "1", "--dt", "1", "--set", "L_tot=40",
                 "--out", str(again)]) == 0
    assert again.read_text() == csv.read_text()        # the written file reads back the same


@pytest.mark.parametrize("change, expected, hint", [
    (("    1 L(r)                     L_tot", "    1 L(r)                     Rp"),
     "error: concentration of species 'L(r)' 'Rp': unknown identifier 'Rp'",
     "'Rp' is a group; here only parameters are read"),
    (("    1 R_act() Rp/R_tot", "    1 R_act() Rp/R_act2()"),
     "error: function 'R_act' 'Rp/R_act2()': unknown function 'R_act2'",
     "did you mean 'R_act'?"),
    (("    8 0 1 \\\n      ksyn_L #Rule5", "    8 0 1 \\\n      ksyn #Rule5"),
     "error: rate of reaction 8 'ksyn': unknown identifier 'ksyn'", "did you mean 'ksyn_L'?"),
])
def test_errors_give_the_first_line_of_a_continued_line(change, expected, hint, tmp_path,
                                                         capsys):
    path = tmp_path / "bad.net"
    assert change[0] in NETWORK
    path.write_text(NETWORK.replace(*change))
    assert main(["import", str(path), "-o", str(tmp_path / "out.net")]) == 2
    line = NETWORK.splitlines().index(change[0].split("\n")[0]) + 1   # a continued line: its first
    assert capsys.readouterr().err.splitlines() == [f"{path}:{line}: {expected}",
                                                    f"  hint: {hint}"]
    assert not (tmp_path / "out.net").exists()
