"""Output folders are cimloc's own; write errors are one line and exit 2; permissions follow the umask.

The CLI cases run ``python -m cimloc`` as a real process on small procedural inputs.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from cimloc.errors import WriteError
from cimloc.outdirs import MARKER, OutputFolderError, atomic_dir, check_output_dir, clean_leftovers, owned_dir

SRC = str(Path(__file__).resolve().parents[1] / "src")


def cimloc(*args, cwd=None, umask=None, timeout=300, env=None):
    e = {**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1", **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "cimloc", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=e,
        timeout=timeout,
        preexec_fn=(lambda: os.umask(umask)) if umask is not None else None,
    )


def one_line_error(r, *needles):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def tree(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


RENDER = ("render", "--scene", "synthetic", "--scale", "0.05", "--frames", "2")


# --------------------------------------------------------------------- the folder rules, in-process
def test_foreign_folder_is_refused_and_overwrite_keeps_the_users_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputFolderError, match=r"out: holds 1 entries cimloc did not write \(notes.txt\)"):
        check_output_dir(out)
    with pytest.raises(OutputFolderError), atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("x")
    assert tree(out) == {"notes.txt": b"mine"}
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "a.txt").write_text("1")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "b.txt").write_text("2")
    assert json.loads((out / MARKER).read_text())["files"] == ["a.txt", "sub"]
    # the next run replaces cimloc's entries only (a.txt is not written again: it goes, notes.txt stays)
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "sub").mkdir()
        (tmp / "sub" / "c.txt").write_text("3")
    assert tree(out) == {MARKER: (out / MARKER).read_bytes(), "notes.txt": b"mine", "sub/c.txt": b"3"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no partial, old or lock file left beside it


def test_a_name_clash_with_a_users_file_is_refused_before_anything_moves(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("the user's")
    with pytest.raises(OutputFolderError, match="would replace 'metrics.json'"), atomic_dir(out, overwrite=True) as t:
        (t / "metrics.json").write_text("ours")
        (t / "other.txt").write_text("ours")
    assert tree(out) == {"metrics.json": b"the user's"}


def test_own_folder_is_replaced_in_one_step(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("old")
    inode = out.stat().st_ino
    fd = os.open(out, os.O_RDONLY)  # the old folder, as a reader holding it open sees it
    try:
        with atomic_dir(out) as tmp:
            (tmp / "a.txt").write_text("new")
            assert (out / "a.txt").read_text() == "old"  # untouched until the new one is complete
        assert (out / "a.txt").read_text() == "new" and out.stat().st_ino != inode
        assert os.listdir(fd) == []  # the old folder, swapped out whole and removed
    finally:
        os.close(fd)


def test_leftovers_of_a_killed_replacement_are_cleaned_and_a_lost_folder_put_back(tmp_path):
    # the state a kill leaves between the two renames of the non-Linux fallback: no folder, its .old- copy
    old = tmp_path / ".out.old-abc"
    old.mkdir()
    (old / MARKER).write_text(json.dumps({"files": ["a.txt"]}))
    (old / "a.txt").write_text("previous")
    partial = tmp_path / ".out.partial-xyz"
    partial.mkdir()
    (partial / "half.txt").write_text("half")
    clean_leftovers(tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (tmp_path / "out" / "a.txt").read_text() == "previous"


def test_owned_dir_refuses_a_users_folder_and_marks_its_own(tmp_path):
    d = tmp_path / "demo"
    with owned_dir(d) as p:
        (p / "x.txt").write_text("1")
    assert json.loads((d / MARKER).read_text())["files"] == ["x.txt"]
    with owned_dir(d) as p:  # a re-run removes what the last run wrote before writing again
        assert not (p / "x.txt").exists()
        (p / "y.txt").write_text("2")
    (d / "mine.txt").write_text("user")
    with pytest.raises(OutputFolderError, match="mine.txt"), owned_dir(d):
        pass
    assert (d / "mine.txt").read_text() == "user" and (d / "y.txt").is_file()


def test_under_a_regular_file_is_a_write_error_naming_the_reason(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(WriteError, match=r"file/out: cannot write \(.*not a folder"):
        check_output_dir(f / "out")
    with (
        pytest.raises(WriteError, match=r"file/out: cannot write \(.*file: exists and is not a folder"),
        atomic_dir(f / "out"),
    ):
        pass


# --------------------------------------------------------------------- the CLI, as real processes
def test_localize_refuses_a_users_folder_before_running_and_keeps_its_files(tmp_path):
    out = tmp_path / "results"
    (out / "dataset").mkdir(parents=True)
    (out / "dataset" / "depth.txt").write_text("a dataset of the user's")
    before = tree(out)
    r = cimloc("localize", "--dataset", "synthetic", "--frames", "2", "--particles", "5", "-o", out)
    one_line_error(r, str(out), "did not write", "--overwrite")
    assert tree(out) == before


def test_render_overwrite_writes_beside_the_users_files_and_dot_works(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "keep.txt").write_text("mine")
    r = cimloc(*RENDER, "-o", ".", cwd=work)
    one_line_error(r, str(work), "keep.txt")
    r = cimloc(*RENDER, "-o", ".", "--overwrite", cwd=work)
    assert r.returncode == 0, r.stderr
    assert (work / "keep.txt").read_text() == "mine"
    assert sorted(json.loads((work / MARKER).read_text())["files"]) == [
        "depth",
        "depth.txt",
        "groundtruth.txt",
        "intrinsics.json",
    ]
    assert len(list((work / "depth").glob("*.png"))) == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial / lock file beside


def test_write_errors_are_one_line_before_any_work(tmp_path):
    f = tmp_path / "plain_file"
    f.write_text("x")
    r = cimloc(*RENDER, "-o", f / "out")
    one_line_error(r, str(f / "out"), "not a folder")
    cloud = tmp_path / "cloud.ply"
    _write_cloud(cloud, 300)
    # fit --trace to a bad path: refused before fitting, so no map is written either
    r = cimloc("fit", cloud, "--model", "gmm", "-m", "4", "-o", tmp_path / "m.npz", "--trace", f / "t.csv")
    one_line_error(r, str(f / "t.csv"))
    assert not (tmp_path / "m.npz").exists()
    r = cimloc("report", tmp_path, "-o", f / "r.html")
    one_line_error(r, str(f / "r.html"))


_ENOSPC = r"""
import os, sys, tempfile
full = sys.argv[1]
real = tempfile.mkstemp
def mkstemp(*a, **k):  # every temporary output file is a full device: each write gets the kernel's ENOSPC
    fd, name = real(*a, **k)
    os.close(fd)
    os.unlink(name)
    os.symlink(full, name)
    return os.open(name, os.O_WRONLY), name
tempfile.mkstemp = mkstemp
from cimloc.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _full_device(folder: Path) -> Path:
    """A private node of the kernel's full device (/dev/full, 1:7), so that cimloc's chmod of its
    temporary file changes this node's mode and not the system's /dev/full."""
    node = folder / "full"
    os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 7))
    return node


def test_a_full_disk_is_one_line_naming_the_file_and_leaves_nothing(tmp_path):
    dev = tmp_path / "dev"
    dev.mkdir()
    full = _full_device(dev)
    work = tmp_path / "work"
    work.mkdir()
    cloud = work / "cloud.ply"
    _write_cloud(cloud, 300)
    out = work / "m.npz"
    r = subprocess.run(
        [sys.executable, "-c", _ENOSPC, full, "fit", cloud, "--model", "gmm", "-m", "4", "--max-iter", "3", "-o", out],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1"},
        timeout=300,
    )
    one_line_error(r, f"{out}: cannot write (No space left on device)")
    assert sorted(p.name for p in work.iterdir()) == ["cloud.ply"]


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_permissions_follow_the_umask(tmp_path, mask):
    out = tmp_path / "seq"
    r = cimloc(*RENDER, "-o", out, umask=mask)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    assert stat.S_IMODE((out / "depth").stat().st_mode) == 0o777 & ~mask
    for f in [out / "depth.txt", out / "groundtruth.txt", out / MARKER, *out.glob("depth/*.png")]:
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~mask, f


def test_a_request_bigger_than_the_memory_is_refused_with_the_estimate(tmp_path):
    from cimloc.resources import PARTICLE_BYTES, PARTICLE_PIXEL_BYTES, available_memory

    K, N = 10**9, 256
    need = K * N * PARTICLE_PIXEL_BYTES + K * PARTICLE_BYTES
    assert available_memory() < need  # 5.4 TB: no test machine has it
    out = tmp_path / "o"
    r = cimloc("localize", "--dataset", "synthetic", "--particles", K, "--pixels", N, "-o", out)
    line = one_line_error(r, "--particles", f"needs about {need / 1e12:.1f} TB", "available")
    assert "GB available" in line or "MB available" in line
    assert not out.exists()


def _write_cloud(path: Path, n: int) -> None:
    import numpy as np

    from cimloc.datasets import write_ply
    from cimloc.datasets.pointcloud import PointCloud

    pts = np.random.default_rng(0).normal(size=(n, 3))
    write_ply(path, PointCloud(pts))
