"""cimloc.paths: where the shared data folder is looked for, in order, and the error naming every place."""

from __future__ import annotations

import pytest

from cimloc import paths
from cimloc.errors import InputError


def test_the_environment_variable_comes_first(tmp_path, monkeypatch):
    monkeypatch.setenv("CIMLOC_SHARED_DATA", str(tmp_path))
    assert paths.shared_data_dir() == tmp_path


def test_beside_the_repository_then_beside_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("CIMLOC_SHARED_DATA", raising=False)
    repo, work = tmp_path / "a" / "repo", tmp_path / "b" / "work"
    repo.mkdir(parents=True)
    work.mkdir(parents=True)
    monkeypatch.setattr(paths, "REPO_ROOT", repo)
    monkeypatch.chdir(work)
    with pytest.raises(InputError, match="shared data folder not found; looked in ") as e:
        paths.shared_data_dir()
    assert str(tmp_path / "a" / "shared" / "data") in str(e.value) and "CIMLOC_SHARED_DATA" in str(e.value)
    (tmp_path / "b" / "shared" / "data").mkdir(parents=True)
    assert paths.shared_data_dir() == tmp_path / "b" / "shared" / "data"
    (tmp_path / "a" / "shared" / "data").mkdir(parents=True)
    assert paths.shared_data_dir() == tmp_path / "a" / "shared" / "data"
    assert paths.outputs_dir() == work / "outputs"
