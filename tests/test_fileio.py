"""The package's file formats: atomic writes and npz + JSON metadata, never pickles."""

import json

import numpy as np
import pytest

from cimloc.errors import FormatError, InputError
from cimloc.fileio import load_npz, read_json, save_npz, write_json
from cimloc.outdirs import atomic_dir


def test_npz_round_trip_exact(tmp_path):
    a = np.random.default_rng(0).normal(size=(5, 3))
    p = save_npz(tmp_path / "m.npz", {"a": a, "n": np.arange(4)}, kind="test.Thing", version=2, meta={"note": "x"})
    data, meta = load_npz(p, kind="test.Thing", version=2, required=("a",))
    assert np.array_equal(data["a"], a) and data["a"].dtype == a.dtype
    assert meta == {"kind": "test.Thing", "format_version": 2, "note": "x"}


def test_npz_rejects_other_kind_version_and_corruption(tmp_path):
    p = save_npz(tmp_path / "m.npz", {"a": np.zeros(2)}, kind="test.Thing", version=3)
    with pytest.raises(FormatError, match="expected a 'test.Other'"):
        load_npz(p, kind="test.Other", version=3)
    with pytest.raises(FormatError, match="format version 3"):
        load_npz(p, kind="test.Thing", version=2)
    with pytest.raises(FormatError, match="field 'b'"):
        load_npz(p, kind="test.Thing", version=3, required=("b",))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="bad.npz") as err:
        load_npz(bad, kind="test.Thing", version=1)
    assert "no zip header" in str(err.value) and "pickle" not in str(err.value)  # not NumPy's pickle hint
    with pytest.raises(InputError, match="not found"):
        load_npz(tmp_path / "missing.npz", kind="test.Thing", version=1)


def test_npz_refuses_object_arrays(tmp_path):
    with pytest.raises(ValueError, match="pickle"):
        save_npz(tmp_path / "o.npz", {"o": np.array([{}], dtype=object)}, kind="k", version=1)
    assert not list(tmp_path.iterdir())


def test_json_round_trip_and_bad_json(tmp_path):
    p = write_json(tmp_path / "x.json", {"a": np.float32(1.5), "b": np.arange(3)})
    assert read_json(p) == {"a": 1.5, "b": [0, 1, 2]}
    (tmp_path / "y.json").write_text("{oops")
    with pytest.raises(FormatError, match="y.json"):
        read_json(tmp_path / "y.json")


def test_atomic_dir_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as d:
            (d / "half.txt").write_text("partial")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with atomic_dir(target) as d:
        (d / "done.txt").write_text("ok")
    assert (target / "done.txt").read_text() == "ok"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_input_error_names_file_line_field():
    e = InputError("expected 7 columns, found 6", path="a/b.pose", line=3, field="pose")
    assert str(e) == "a/b.pose, line 3, field 'pose': expected 7 columns, found 6"
    assert json.dumps(str(e))
