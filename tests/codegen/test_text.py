"""Readable equation printouts."""

from __future__ import annotations

from netdsl.codegen.text import equations_latex, equations_text, sparsity_text


def test_plain_text_names_hill(systems):
    text = equations_text(systems["aneurysm_prescribed"]())
    lines = text.splitlines()
    assert lines[0] == "dMAPK/dt = -MAPK*k_d + k_H*Hill(TGFb, n, EC50)"
    assert "Pos(1 - Hill(TIMP, n, EC50))" in lines[2]
    assert lines[-1] == "TGFb = c_max*exp(-Abs(Z)**3/3)"


def test_latex_names_hill(systems):
    latex = equations_latex(systems["aneurysm"]())
    assert latex.startswith("\\begin{aligned}") and latex.endswith("\\end{aligned}")
    assert latex.count("\\frac{d") == 4
    assert "\\operatorname{Hill}\\left(TGFb, n, EC_{50}\\right)" in latex
    assert "\\operatorname{Pos}" in latex


def test_sparsity_text(compiled):
    cs = compiled("aneurysm")
    assert sparsity_text(cs.sparsity, cs.state_names).splitlines()[3] == " MMP x . x x"
