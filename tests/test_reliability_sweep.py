"""A results folder has one writer and never mixes sweeps; damaged results are handled; clusters fail cleanly
(cimloc.studies.runner; the Slurm job script of cimloc.studies.slurm).

Real processes throughout: ``python -m cimloc sweep`` holding the lock while a second one
is refused, a real Dask scheduler without workers, truncated Parquet files.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from contextlib import ExitStack
from pathlib import Path

import pytest

from cimloc.locks import is_locked
from cimloc.studies import StudyError, Sweep, execute_cell, read_results, run_sweep
from cimloc.studies.runner import open_client
from cimloc.studies.store import ResultStore

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC, "CIMLOC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
SETTINGS = {"true_k": 4, "n_points": 2000}


def sweep_args(out, *extra, k="2,4", trials=1, seed=0):
    return ["sweep", "kmeans-check", "--k", k, "--trials", str(trials), "--points", "2000", "--seed", str(seed),
            "--workers", "1", "-o", str(out), *map(str, extra)]  # fmt: skip


def cimloc(*args, timeout=300, cwd=None, env=None):
    return subprocess.run(
        [sys.executable, "-m", "cimloc", *map(str, args)], capture_output=True, text=True,
        env={**ENV, **(env or {})}, timeout=timeout, cwd=cwd,
    )  # fmt: skip


def last_line_error(r, code, *needles):
    assert r.returncode == code, r.stderr
    assert "Traceback" not in r.stderr
    line = r.stderr.strip().splitlines()[-1]
    for n in needles:
        assert n in line, line
    return line


def _sweep(seed=0, k=(2, 4)):
    return Sweep(kind="kmeans-check", grid={"k": k}, trials=1, scenes=("none",), settings=SETTINGS, base_seed=seed)


def test_a_second_sweep_on_a_locked_folder_is_refused_naming_the_first(tmp_path):
    out = tmp_path / "s"
    first = subprocess.Popen(
        [sys.executable, "-m", "cimloc", *sweep_args(out, k="1,2,3,4,5,6,7,8", trials=30)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    try:
        t0 = time.monotonic()
        while not is_locked(out / ".lock"):
            assert first.poll() is None and time.monotonic() - t0 < 200, first.stderr and first.stderr.read()
            time.sleep(0.1)
        r = cimloc(*sweep_args(out, k="1,2,3,4,5,6,7,8", trials=30, seed=1))
        line = last_line_error(r, 2, f"results folder {out}", f"process {first.pid}", "cimloc sweep kmeans-check")
        assert len(r.stderr.strip().splitlines()) == 1, line
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    assert first.returncode == 130
    m = json.loads((out / "manifest.json").read_text())
    assert m["sweep"]["base_seed"] == 0  # the refused sweep wrote nothing
    assert all(c["seed"] == pq_seed for c, pq_seed in _cell_seeds(out, m))


def _cell_seeds(out, m):
    import pyarrow.parquet as pq

    by_id = {c["id"]: c for c in m["cells"]}
    for p in (out / "cells").glob("*.parquet"):
        seeds = set(pq.read_table(p, columns=["seed"]).column("seed").to_pylist())
        assert len(seeds) == 1
        yield by_id[p.stem], seeds.pop()


def test_another_seed_or_a_lost_manifest_never_adopts_old_cells(tmp_path):
    out = tmp_path / "s"
    run_sweep(_sweep(0), out, n_workers=1)
    with pytest.raises(StudyError, match="base_seed: folder has 0, this run asks 1"):
        run_sweep(_sweep(1), out, n_workers=1)
    (out / "manifest.json").unlink()
    with pytest.raises(StudyError, match="holds 2 cell files but no manifest.json"):
        run_sweep(_sweep(1), out, n_workers=1)
    # a cell file of seed 0 copied into a seed-1 folder (same cell id: the id does not hold the seed) is caught
    other = tmp_path / "t"
    run_sweep(_sweep(1, k=(2,)), other, n_workers=1)
    cid = _sweep(1, k=(2,)).cells()[0].id
    (other / "cells" / f"{cid}.parquet").write_bytes((out / "cells" / f"{cid}.parquet").read_bytes())
    with pytest.raises(StudyError, match=rf"{cid}.parquet, field 'seed': holds results computed with seed"):
        read_results(other)
    with pytest.raises(StudyError, match="another base seed or settings"):
        run_sweep(_sweep(1, k=(2,)), other, n_workers=1)


def test_a_truncated_cell_file_is_named_moved_aside_and_run_again(tmp_path, caplog):
    out = tmp_path / "s"
    sw = _sweep(0)
    run_sweep(sw, out, n_workers=1)
    reference = {c.id: execute_cell(c)[0]["distortion_m2"] for c in sw.cells()}
    victim = ResultStore(out).cell_path(sw.cells()[1].id)
    victim.write_bytes(victim.read_bytes()[:100])  # truncated by hand
    with pytest.raises(StudyError, match=rf"{victim}: unreadable cell file.*re-run the sweep to move it aside"):
        read_results(out)
    caplog.clear()
    run = run_sweep(sw, out, n_workers=1)
    err = "\n".join(r.getMessage() for r in caplog.records if r.name == "cimloc.studies.store")
    assert (run.n_skipped, run.n_run) == (1, 1)
    assert f"{victim}" in err and "moved to" in err and "runs again" in err
    assert [p.name.split(".")[0] for p in (out / "damaged").iterdir()] == [victim.stem]
    df, _ = read_results(out, require_complete=True)
    assert dict(zip(df["cell_id"], df["distortion_m2"])) == reference


def test_report_refuses_a_corrupt_manifest_and_nothing_to_report(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = cimloc("report", empty, "-o", tmp_path / "r.html")
    last_line_error(r, 2, str(empty), "nothing to report")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text('{"format": "cimloc.sw')
    r = cimloc("report", bad, "-o", tmp_path / "r.html")
    last_line_error(r, 2, str(bad / "manifest.json"), "unreadable sweep manifest")
    assert not (tmp_path / "r.html").exists()


def test_bad_cluster_requests_are_refused_and_create_nothing(tmp_path):
    out = tmp_path / "s"
    last_line_error(cimloc(*sweep_args(out)[:-4], "--workers", "0", "-o", out), 2, "--workers", "at least 1")
    r = cimloc(*sweep_args(out)[:-4], "--scheduler", "tcp://127.0.0.1:1", "-o", out, timeout=120)
    last_line_error(r, 2, "cannot connect to the scheduler at tcp://127.0.0.1:1")
    (tmp_path / "sched.json").write_text("{}")
    r = cimloc(*sweep_args(out)[:-4], "--scheduler-file", tmp_path / "sched.json", "-o", out)
    last_line_error(r, 2, "sched.json", "not a Dask scheduler file")
    user = tmp_path / "mine"
    user.mkdir()
    (user / "thesis.tex").write_text("x")
    last_line_error(cimloc(*sweep_args(user)), 2, str(user), "thesis.tex")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "sched.json"]
    assert [p.name for p in user.iterdir()] == ["thesis.tex"]


def test_a_partly_failed_sweep_exits_3_and_keeps_the_finished_cells(tmp_path):
    out = tmp_path / "s"
    # k-means with k = 0 raises in the cell: those cells fail, the others finish
    r = cimloc(*sweep_args(out, k="2,0"), timeout=300)
    last_line_error(r, 3, "1 of 2 cells failed", "re-run")
    df, _ = read_results(out)
    assert list(df["k"]) == [2]


@pytest.fixture
def scheduler(tmp_path):
    """A real ``dask scheduler`` process (no workers) and its scheduler file."""
    f = tmp_path / "scheduler.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
         "--scheduler-file", str(f), "--dashboard-address", "127.0.0.1:0", "--no-show"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
    )  # fmt: skip
    t0 = time.monotonic()
    while not f.is_file() or not f.read_text().strip():
        assert proc.poll() is None and time.monotonic() - t0 < 120
        time.sleep(0.1)
    yield f
    proc.terminate()
    proc.wait(timeout=60)


def test_a_sweep_without_workers_says_so_and_exits_4(tmp_path, scheduler):
    out = tmp_path / "s"
    r = cimloc(*sweep_args(out)[:-4], "--scheduler-file", scheduler, "--worker-timeout", "3", "-o", out)
    last_line_error(r, 4, "no Dask workers for 3 s", "re-run resumes")
    assert (out / "manifest.json").is_file() and not list((out / "cells").iterdir())


def test_two_workers_elsewhere_get_the_inputs_shipped_and_the_same_numbers(tmp_path, scheduler):
    """Workers started by hand in another folder; the client finds them through $DASK_SCHEDULER_ADDRESS."""
    from distributed import Client

    from cimloc.datasets import procedural_scene, write_tum_sequence
    from cimloc.geometry import PinholeCamera
    from cimloc.studies.scenes import load_scene

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    workers = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_worker",
                "--scheduler-file",
                str(scheduler),
                "--nthreads",
                "1",
                "--no-dashboard",
            ],
            cwd=elsewhere,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=ENV,
        )  # fmt: skip
        for _ in range(2)
    ]
    try:
        client_dir = tmp_path / "client"
        client_dir.mkdir()
        scene = procedural_scene(3, n_frames=3, n_points=2000, camera=PinholeCamera.rgbd_scenes_v2().scaled(0.05))
        write_tum_sequence(client_dir / "seq", scene.sequence())
        here = load_scene(str(client_dir / "seq"), 3)
        address = json.loads(scheduler.read_text())["address"]
        with ExitStack() as stack:
            cl = stack.enter_context(Client(address))
            cl.wait_for_workers(2, timeout=120)
            # the worker processes run elsewhere and cannot see the relative path
            assert cl.run(os.getcwd) == {a: str(elsewhere) for a in cl.nthreads()}
            assert set(cl.run(lambda: os.path.exists("seq")).values()) == {False}
        out = client_dir / "out"
        # a sweep over the relative scene, its cluster found through DASK_SCHEDULER_ADDRESS: the scene is shipped
        r = cimloc(*sweep_args(out)[:-4], "--scenes", "seq", "-o", out, cwd=client_dir,
                   env={"DASK_SCHEDULER_ADDRESS": address})  # fmt: skip
        assert r.returncode == 0, r.stderr
        df, m = read_results(out, require_complete=True)
        sw = Sweep(kind="kmeans-check", grid={"k": (2, 4)}, scenes=("seq",), settings=SETTINGS)
        ref = {c.id: execute_cell(c)[0]["distortion_m2"] for c in sw.cells()}
        assert dict(zip(df["cell_id"], df["distortion_m2"])) == ref

        def local_copy_of_seq():  # nested: shipped to the workers by value
            from cimloc.studies import scenes

            p = scenes.LOCAL_COPIES.get("seq")
            return None if p is None else str(p)

        with Client(address) as cl:
            copies = cl.run(local_copy_of_seq)
        assert any(v and "cimloc-shipped-" in v for v in copies.values()), copies
        r = subprocess.run(
            [sys.executable, "-c", _SHIP_CHECK, address],
            capture_output=True, text=True, env={**ENV, "DASK_SCHEDULER_ADDRESS": address}, cwd=client_dir,
            timeout=300,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        got = json.loads(r.stdout.strip().splitlines()[-1])
        # each worker read the shipped copy (its own temporary folder), got the numba setting and no progress bars
        assert len(got["where"]) == 2 and all("cimloc-shipped-" in w for w in got["where"])
        assert got["env"] == [["1", "1"], ["1", "1"]]
        # the scene the workers loaded from the relative path is the one loaded here, frame and map points alike
        assert got["frames"] == [3, 3] and got["points"] == [len(here.map_points)] * 2
        assert got["depth_sum"] == [float(here.sequence[2].depth_m.sum())] * 2
    finally:
        for w in workers:
            w.terminate()
        for w in workers:
            w.wait(timeout=60)


# Run in the client's folder: ship the relative scene folder to the two workers and have each load it through the
# scene loader, as a sweep cell does, reporting where it read it, what it read and the environment it runs with.
_SHIP_CHECK = r"""
import json, os, sys
from distributed import Client
from cimloc.studies.runner import check_workers, execute_cell
from cimloc.studies.shipping import install, pack_scenes

def probe(shipped):
    from cimloc.studies.runner import apply_worker_env
    from cimloc.studies import scenes
    import numba
    apply_worker_env(1)
    install(shipped)
    sd = scenes.load_scene("seq", 3)  # the spec as typed on the client, relative to a folder the worker lacks
    return (str(scenes.LOCAL_COPIES["seq"]), len(sd.sequence), len(sd.map_points),
            float(sd.sequence[2].depth_m.sum()), [os.environ["CIMLOC_NO_PROGRESS"], str(numba.get_num_threads())])

with Client(sys.argv[1]) as cl:
    assert check_workers(cl) == 2
    fut = cl.scatter(pack_scenes(["seq"]), broadcast=True, hash=False)
    workers = list(cl.nthreads())
    res = [cl.submit(probe, fut, workers=[w], pure=False).result() for w in workers]
print(json.dumps({"where": [r[0] for r in res], "frames": [r[1] for r in res], "points": [r[2] for r in res],
                  "depth_sum": [r[3] for r in res], "env": [r[4] for r in res]}))
"""


def test_no_dashboard_unless_asked(tmp_path):
    with ExitStack() as stack:
        client = open_client(stack, n_workers=1)
        port = client.cluster.scheduler.http_server.port
        assert port != 8787
        with pytest.raises(urllib.request.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)


def test_slurm_job_script_carries_the_worker_environment(tmp_path):
    r = cimloc("sweep", "kmeans-check", "--cluster", "slurm", "--jobs", "2", "--job-cores", "3",
               "--job-memory", "6GB", "--job-queue", "short", "--job-account", "lab", "--print-job-script",
               "-o", tmp_path / "s")  # fmt: skip
    assert r.returncode == 0, r.stderr
    script = r.stdout
    for line in ("#SBATCH -J cimloc-sweep", "#SBATCH -p short", "#SBATCH -A lab", "#SBATCH --cpus-per-task=3",
                 "export NUMBA_NUM_THREADS=1", "export CIMLOC_NO_PROGRESS=1"):  # fmt: skip
        assert line in script, script
    assert f"{sys.executable} -m distributed.cli.dask_worker tcp://" in script
    assert "--nworkers 3" in script and "--nthreads 1" in script
    assert not (tmp_path / "s").exists()


def test_a_worker_with_another_cimloc_is_refused_before_anything_is_written(tmp_path, scheduler):
    import shutil

    other = tmp_path / "other-install"
    shutil.copytree(Path(SRC) / "cimloc", other / "cimloc", ignore=shutil.ignore_patterns("__pycache__"))
    init = other / "cimloc" / "__init__.py"
    init.write_text(init.read_text().replace('__version__ = "', '__version__ = "0.0.0-other+'))
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler), "--nthreads", "1",
         "--no-dashboard"],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**ENV, "PYTHONPATH": str(other)},
    )  # fmt: skip
    try:
        from distributed import Client

        with Client(json.loads(scheduler.read_text())["address"]) as cl:
            cl.wait_for_workers(1, timeout=120)
        out = tmp_path / "s"
        r = cimloc(*sweep_args(out)[:-4], "--scheduler-file", scheduler, "-o", out)
        line = last_line_error(r, 2, "worker tcp://", "runs cimloc '0.0.0-other+", "install the same versions")
        assert len(r.stderr.strip().splitlines()) == 1, line
        assert not out.exists()
    finally:
        worker.terminate()
        worker.wait(timeout=60)


def test_a_local_sweep_bigger_than_the_memory_is_refused_with_the_estimate(tmp_path):
    out = tmp_path / "s"
    r = cimloc("sweep", "variability", "--particles", 10**9, "--workers", "2", "-o", out)
    last_line_error(r, 2, "--particles", "2 workers", "needs about", "available")
    assert not out.exists()


def test_leftover_temporary_cell_files_of_a_killed_sweep_are_removed_on_resume(tmp_path):
    out = tmp_path / "s"
    sw = _sweep(0, k=(2,))
    run_sweep(sw, out, n_workers=1)
    stray = out / "cells" / f".{sw.cells()[0].id}.parquet.k1x2.parquet"  # what atomic_path leaves when killed
    stray.write_bytes(b"half a cell")
    run = run_sweep(sw, out, n_workers=1)
    assert (run.n_skipped, run.n_run) == (1, 0)
    assert sorted(p.name for p in (out / "cells").iterdir()) == [f"{sw.cells()[0].id}.parquet"]


_PROVENANCE = r"""
import json, sys
from pathlib import Path
from cimloc.studies.provenance import git_revision, installed_revision
print(json.dumps([installed_revision(), git_revision(Path(sys.argv[1]))]))
"""


def test_provenance_of_an_installed_copy_comes_from_its_metadata(tmp_path):
    """An installed distribution (found by importlib.metadata) without a git checkout records its VCS commit."""
    site = tmp_path / "site"
    dist = site / "cimloc-0.1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: cimloc\nVersion: 0.1.0\n")
    commit = "0123456789abcdef0123456789abcdef01234567"
    url = {"url": "https://example.org/cimloc.git", "vcs_info": {"vcs": "git", "commit_id": commit}}
    (dist / "direct_url.json").write_text(json.dumps(url))
    r = subprocess.run(
        [sys.executable, "-c", _PROVENANCE, str(tmp_path / "no-checkout")],
        capture_output=True, text=True, timeout=120, env={**ENV, "PYTHONPATH": f"{site}{os.pathsep}{SRC}"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == [commit, commit]
    (dist / "direct_url.json").unlink()  # a plain wheel install: the version is what is known
    r = subprocess.run(
        [sys.executable, "-c", _PROVENANCE, str(tmp_path / "no-checkout")],
        capture_output=True, text=True, timeout=120, env={**ENV, "PYTHONPATH": f"{site}{os.pathsep}{SRC}"},
    )  # fmt: skip
    assert json.loads(r.stdout) == ["cimloc==0.1.0", "cimloc==0.1.0"]
