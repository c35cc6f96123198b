"""The SBML constructs of the PEtab benchmark models in docs/reports/petab-benchmarks.md, each
in a small model of our own against libroadrunner on the same file: a dose switched on and
changed by a piecewise function of time in an assignment rule (Brannmark_JBC2010), Hill terms
with a parameter exponent, ln(2) in kinetic laws and initial values from initial assignments
(Elowitz_Nature2000, Borghans_BiophysChem1997), and a species id netdsl reserves (X) renamed
and read back under its own id."""

from __future__ import annotations

import numpy as np

from netdsl.formats import convert, load_model
from tests.formats.conftest import (antimony_sbml, assert_close_to_peak, run_netdsl,
                                    run_roadrunner)

# a receptor cycle driven by insulin := d1 from t1 on, plus d2 from t2 on
DOSE_STEPS = """
model dose_steps
  compartment cyt = 1;
  species R in cyt = 10, Rp in cyt = 0, X in cyt = 5, Xp in cyt = 0;
  k1 = 0.8; k2 = 0.3; k3 = 0.05; k4 = 0.4;
  d1 = 1.2; t1 = 0; d2 = 8.8; t2 = 4;
  insulin := d1*piecewise(0, time - t1 < 0, 1) + d2*piecewise(0, time - t2 < 0, 1);
  R1: R -> Rp; cyt*k1*insulin*R;
  R2: Rp -> R; cyt*k2*Rp;
  R3: X -> Xp; cyt*k3*Rp*X;
  R4: Xp -> X; cyt*k4*Xp;
end
"""

# a three-gene ring with Hill repression of a parameter exponent, half-lives through ln(2)
# and initial values assigned from parameters
HILL_RING = """
model hill_ring
  compartment cell = 1;
  species A in cell, B in cell, C in cell;
  init_A = 3; init_B = 0.5; init_C = 1.5;
  A = init_A; B = init_B; C = init_C;
  tau = 2.5; KM = 0.7; n = 2.6; vmax = 4; v0 = 0.01;
  R1: A -> ; cell*A*ln(2)/tau;
  R2: B -> ; cell*B*ln(2)/tau;
  R3: C -> ; cell*C*ln(2)/tau;
  R4: -> A; cell*(v0 + vmax*KM^n/(KM^n + C^n));
  R5: -> B; cell*(v0 + vmax*KM^n/(KM^n + A^n));
  R6: -> C; cell*(v0 + vmax*KM^n/(KM^n + B^n));
end
"""


def _file(tmp_path, name, text):
    path = tmp_path / f"{name}.xml"
    path.write_text(antimony_sbml(text))
    return path


def test_dose_steps_in_an_assignment_rule_follow_roadrunner(tmp_path):
    path = _file(tmp_path, "dose_steps", DOSE_STEPS)
    t, cols = run_netdsl(load_model(path), 8.0, 0.05)
    ref = run_roadrunner(path.read_text(), t, ["R", "Rp", "X", "Xp"])
    for name in ("R", "Rp", "X", "Xp"):
        assert_close_to_peak(cols[name], ref[name], name)
    # the second dose doubles the phosphorylated share within the two time units after t2 = 4
    at = {s: cols["Rp"][np.argmin(abs(t - s))] for s in (3.9, 6.0)}
    assert at[6.0] > 1.05 * at[3.9]


def test_step_times_and_doses_stay_parameters(tmp_path):
    """PEtab conditions set t1, d1, t2, d2 per condition: the import keeps them parameters."""
    path = _file(tmp_path, "dose_steps", DOSE_STEPS)
    text = convert(path)
    for name in ("d1", "t1", "d2", "t2"):
        assert f"\nparam {name} = " in text
    t, cols = run_netdsl(load_model(path), 8.0, 0.05, params={"t2": 2.0, "d2": 0.0})
    ref = run_roadrunner(path.read_text().replace('id="t2" value="4"', 'id="t2" value="2"')
                         .replace('id="d2" value="8.8"', 'id="d2" value="0"'), t, ["Rp"])
    assert_close_to_peak(cols["Rp"], ref["Rp"], "Rp")


def test_hill_ring_with_assigned_initial_values_follows_roadrunner(tmp_path):
    path = _file(tmp_path, "hill_ring", HILL_RING)
    network = load_model(path)
    t, cols = run_netdsl(network, 40.0, 0.1, params={"init_A": 2.0})
    text = path.read_text().replace('id="init_A" value="3"', 'id="init_A" value="2"')
    ref = run_roadrunner(text, t, ["A", "B", "C"])
    assert cols["A"][0] == 2.0 and cols["B"][0] == 0.5
    for name in ("A", "B", "C"):
        assert_close_to_peak(cols[name], ref[name], name)


def test_a_reserved_species_id_is_renamed_and_read_back(tmp_path):
    """netdsl reserves X (an input): the species becomes X_ in the .net text, and the name
    map brings its column back as X."""
    path = _file(tmp_path, "dose_steps", DOSE_STEPS)
    text = convert(path)
    assert "# rename: X_ <- X" in text and "species X_ [" in text
    t, cols = run_netdsl(load_model(path), 2.0, 0.5)
    assert "X" in cols and "X_" not in cols
    ref = run_roadrunner(path.read_text(), t, ["X"])
    assert_close_to_peak(cols["X"], ref["X"], "X")
