"""A new parameter value through the Python API reuses the compiled network (issue 29)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import netdsl

ANEURYSM = Path(__file__).resolve().parents[2] / "models" / "aneurysm.net"


def test_new_values_share_one_compiled_module(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("NETDSL_CACHE", str(tmp_path))
    model = netdsl.load_model(ANEURYSM)
    runs = {kd: model.simulate(4, 1, inputs={"TGFb": 0.5}, params={"kd": kd})
            for kd in (1.3, 1.4, 2.0)}
    kernels = {kd: model.compile({"kd": kd}, fixed_inputs="TGFb") for kd in runs}
    assert len({id(k.kernels) for k in kernels.values()}) == 1
    assert len(list(tmp_path.glob("netdsl_kernels_*.py"))) == 1
    assert [k.p_default[k.param_index("kd")] for k in kernels.values()] == [1.3, 1.4, 2.0]
    assert capfd.readouterr().err.count("compiling kernels") <= 1
    for kd, run in runs.items():
        # MAPK' = kH Hill(TGFb) - kd MAPK, Hill(0.5) = 0.5 at EC50 = 0.5, from MAPK(0) = 0
        assert run["MAPK"] == pytest.approx(0.5 * (1 - np.exp(-kd * run.t)) / kd,
                                            rel=1e-6, abs=1e-9)


def test_a_misspelt_parameter_suggests_the_name():
    model = netdsl.load_model(ANEURYSM)
    with pytest.raises(netdsl.NetdslError) as info:
        model.simulate(1, 0.5, params={"kdd": 1})
    assert str(info.value).splitlines()[1].startswith("  hint: did you mean 'kd'? parameters:")
