"""Mechanics alone on DOLFINx: the box under a follower pressure has the neo-Hookean uniaxial
answer (tests/driver/test_load_path.py), as on scikit-fem."""

import pytest

pytest.importorskip("dolfinx")

from tests.driver.test_load_path import check_uniaxial, run  # noqa: E402


@pytest.mark.parametrize("order", [1, 2])
def test_box_under_follower_pressure_on_dolfinx(tmp_path, order):
    check_uniaxial(run(tmp_path, backend="dolfinx", order=order))
