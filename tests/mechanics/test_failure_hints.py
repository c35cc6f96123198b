"""A mechanics solve that fails says what was tried (converged steps, halvings, the last step)
and what to try, naming the scene keys and their values: more halvings, smaller load steps or a
lower pressure for the pressure ramp; more halvings, a smaller time.dt or a lower
pressure for a growth increment."""

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from netdsl.driver.equilibrium import Equilibrium
from netdsl.driver.timing import Timer
from netdsl.errors import SolverError

ROOT = Path(__file__).resolve().parents[2]
NETDSL = str(Path(sys.executable).with_name("netdsl"))


class Diverging:
    """A MechanicsSolver whose every solve fails, counting the solves."""

    def __init__(self):
        self.solves = 0

    def solve(self, theta, pressure, revision=False):
        self.solves += 1
        raise SolverError("Newton did not converge in 25 iterations")


def _equilibrium(pressure, ramp_steps=10, max_cuts=6):
    plan = SimpleNamespace(pressure=pressure, ramp_steps=ramp_steps, max_cuts=max_cuts)
    return Equilibrium(Diverging(), plan, Timer())


def test_a_failed_ramp_step_suggests_more_cuts_smaller_steps_or_a_lower_pressure():
    eq = _equilibrium(0.5)
    with pytest.raises(SolverError) as info:
        eq.ramp(np.ones(4))
    assert eq.solver.solves == 7                # the first step and its six halvings
    assert str(info.value) == (
        "pressure ramp stopped at 0 MPa of 0.5 MPa after 0 converged load steps, with the step "
        "halved 6 times (last tried 0.000781 MPa): Newton did not converge in 25 "
        "iterations; try more halvings of the load step (solver.max_cuts = 6, e.g. --set "
        "solver.max_cuts=10), smaller load steps (boundary.pressure.ramp_steps = 10, "
        "e.g. --set boundary.pressure.ramp_steps=100) or a lower pressure "
        "(boundary.pressure.value = 0.5 MPa)")


@pytest.mark.parametrize("pressure, max_cuts, tail", [
    (0.016, 6, "try more halvings of the increment (solver.max_cuts = 6, e.g. --set "
     "solver.max_cuts=10), a smaller time.dt or a lower pressure (boundary.pressure.value = "
     "0.016 MPa)"),
    (0.0, 30, "try a smaller time.dt"),
])
def test_a_failed_growth_increment_suggests_more_cuts_a_smaller_step_or_a_lower_pressure(
        pressure, max_cuts, tail):
    eq = _equilibrium(pressure, max_cuts=max_cuts)
    state = SimpleNamespace(theta=np.full(4, 1.1), theta_mech=np.ones(4))
    with pytest.raises(SolverError) as info:
        eq.solve(state, 0.5)
    assert eq.solver.solves == max_cuts + 1
    assert str(info.value) == (f"mechanics did not converge at t = 0.5 year after 0 converged "
                               f"parts (0 of the growth increment), with the increment halved "
                               f"{max_cuts} times (last tried {0.5**max_cuts:.3g} of it): "
                               f"Newton did not converge in 25 iterations; {tail}")


def test_a_diverging_pressure_says_what_to_try_on_the_command_line(tmp_path):
    import subprocess
    proc = subprocess.run([NETDSL, "simulate", str(ROOT / "models" / "aneurysm_case1.toml"),
                           "--set", "boundary.pressure.value=50", "--set",
                           'mesh.resolution="coarse"', "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("pressure ramp stopped at ") and last.endswith(
        "; try more halvings of the load step (solver.max_cuts = 6, e.g. --set "
        "solver.max_cuts=10), smaller load steps (boundary.pressure.ramp_steps = 10, "
        "e.g. --set boundary.pressure.ramp_steps=100) or a lower pressure "
        "(boundary.pressure.value = 50 MPa)"), last
