"""Model files that cannot be read as what they claim to be: one printable error line (and a
hint) naming the file, line and column, exit status 2."""

from __future__ import annotations

import pytest

from netdsl.cli import main

NET = b"species A [init = 1]\n# caf\xe9 \x1b[31mred\x1b[0m\nA -> @ 0.1\n"
BNG = (b"begin parameters\n  1 k 0.1  # \xe9\xff\nend parameters\nbegin species\n  1 A() 1\n"
       b"end species\nbegin reactions\n  1 1 0 k\nend reactions\n")


def _error(capsys, args) -> list[str]:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert all(ch.isprintable() for line in err.splitlines() for ch in line), repr(err)
    return err.strip().splitlines()


@pytest.mark.parametrize("name, data, where, byte, offset", [
    ("latin1.net", NET, "2:6", "0xe9", 26),
    ("bionetgen.net", BNG, "2:14", "0xe9", 30),
])
@pytest.mark.parametrize("command", ["simulate", "compile", "export"])
def test_bytes_that_are_not_utf8_name_line_and_offset(command, name, data, where, byte,
                                                     offset, tmp_path, capsys):
    path = tmp_path / name
    path.write_bytes(data)
    extra = {"simulate": ["--t-end", "1", "--dt", "1"], "compile": [],
             "export": ["--to", "sbml", "-o", str(tmp_path / "out.xml")]}[command]
    lines = _error(capsys, [command, str(path), *extra])
    assert lines == [f"{path}:{where}: error: the file is not UTF-8 text (byte {byte} at "
                     f"byte offset {offset} cannot be decoded)",
                     "  hint: save the file as UTF-8 (plain ASCII is UTF-8)"]
    assert not (tmp_path / "out.xml").exists()


@pytest.mark.parametrize("text, where", [
    ("<html><body/></html>\n", "1:1"),
    ('<?xml version="1.0"?>\n<!-- <sbml> in a comment? no -->\n  <html/>\n', "3:3"),
])
def test_xml_that_is_not_sbml_names_its_root_element(text, where, tmp_path, capsys):
    path = tmp_path / "page.xml"
    path.write_text(text.replace("<sbml>", "sbml"))
    lines = _error(capsys, ["simulate", str(path), "--t-end", "1", "--dt", "1"])
    assert lines[0] == f"{path}:{where}: error: an XML file that is not SBML (no <sbml> element)"
    assert len(lines) == 2 and lines[1].startswith("  hint: netdsl reads SBML")


def test_sbml_without_a_model_names_line_1(tmp_path, capsys):
    path = tmp_path / "empty.xml"
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n'
                    '<sbml xmlns="http://www.sbml.org/sbml/level3/version2/core" level="3" '
                    'version="2"/>\n')
    lines = _error(capsys, ["import", str(path)])
    assert lines[0].startswith(f"{path}:2") and "the SBML document has no <model>" in lines[0]
