"""The growth driver: a stepper (`stepper.py`: the state, `state.py`, stepped by a time scheme,
`euler.py` or `trbdf2.py`, with the mechanics, the coupling and the diffusion in their own
modules) run by a run manager (`manager.py`)."""

from netdsl.driver.manager import run as run_plan

__all__ = ["run_plan"]
