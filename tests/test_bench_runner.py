"""``python -m benchmarks``' own command line: module names and the load it runs beside."""

from __future__ import annotations

import pytest
from benchmarks.__main__ import _parse, main
from benchmarks.load import CONDITIONS


def test_an_unknown_module_is_refused_with_status_2(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["no_such_module"]) == 2
    assert "no benchmark module no_such_module" in capsys.readouterr().err
    assert not (tmp_path / "outputs").exists()  # nothing written


def test_the_load_is_one_of_the_benchmarks_own():
    assert _parse([]).load == "idle"
    assert _parse(["--load", "spinner", "cim"]).names == ["cim"]
    with pytest.raises(SystemExit):
        _parse(["--load", "busy"])
    assert set(CONDITIONS) == {"idle", "spinner", "churn"}
