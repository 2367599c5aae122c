"""Run every benchmark module and write ``outputs/bench/results.json``.

``python -m benchmarks [NAME ...]`` runs only the modules ``bench_NAME.py`` named.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path

import benchmarks
from benchmarks.harness import missing
from cimloc.fileio import write_json


def main(argv: list[str]) -> int:
    wanted = set(argv)
    results = []
    for info in sorted(pkgutil.iter_modules(benchmarks.__path__), key=lambda m: m.name):
        if not info.name.startswith("bench_"):
            continue
        short = info.name[len("bench_") :]
        if wanted and short not in wanted:
            continue
        mod = importlib.import_module(f"benchmarks.{info.name}")
        t0 = time.perf_counter()
        print(f"[bench] {short} ...", flush=True)
        for r in mod.rows():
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
    print(f"wrote {out} ({len(results)} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
