"""Run every benchmark module and write ``outputs/bench/results.json``.

``python -m benchmarks [--load {idle,spinner,churn}] [NAME ...]`` runs only the modules
``bench_NAME.py`` named (all of them without a name).  ``--load`` runs the whole benchmark
beside a load the benchmark makes itself (:mod:`benchmarks.load`: ``spinner``, one process
spinning on a core; ``churn``, short-lived processes started at a high rate); every row
then records it in ``params["added_load"]`` (``"no added load"`` by default), and the
results go to ``outputs/bench/results.json`` as without it (``make bench LOAD=spinner``).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time
from pathlib import Path

import benchmarks
from benchmarks.harness import missing
from benchmarks.load import CONDITIONS
from cimloc.fileio import write_json


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description="cimloc's side-by-side benchmarks")
    ap.add_argument("names", nargs="*", help="modules to run (bench_NAME.py); all without a name")
    ap.add_argument(
        "--load",
        choices=sorted(CONDITIONS),
        default="idle",
        help="a load the benchmark makes beside itself for the whole run (default idle: none)",
    )
    return ap.parse_args(argv)


def main(argv: list[str]) -> int:
    a = _parse(argv)
    known = sorted(
        m.name[len("bench_") :] for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )
    unknown = sorted(set(a.names) - set(known))
    if unknown:
        print(
            f"python -m benchmarks: no benchmark module {', '.join(unknown)} (known: {', '.join(known)})",
            file=sys.stderr,
        )
        return 2
    results = []
    with CONDITIONS[a.load]() as added:
        print(f"[bench] added load: {added}", flush=True)
        for short in known:
            if a.names and short not in a.names:
                continue
            mod = importlib.import_module(f"benchmarks.bench_{short}")
            t0 = time.perf_counter()
            print(f"[bench] {short} ...", flush=True)
            for r in mod.rows():
                r["params"].setdefault("added_load", added)
                results.append(r)
                ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.2f}x"
                base = "" if r["baseline_s"] is None else f" vs {r['baseline']} {r['baseline_s'] * 1e3:.3f} ms"
                load = r["params"].get("load_average_1min")
                print(f"  {r['name']}: {r['ours_s'] * 1e3:.3f} ms{base} (ratio {ratio}, load {load:.1f})", flush=True)
                lacks = missing(r)
                if lacks:
                    print(f"  {r['name']}: no {', '.join(lacks)}", flush=True)
            print(f"[bench] {short} done in {time.perf_counter() - t0:.1f} s", flush=True)
    out = Path("outputs/bench/results.json")
    write_json(out, results)
    print(f"wrote {out} ({len(results)} rows, added load: {added})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
