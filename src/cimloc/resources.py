"""Refusing runs that cannot fit: memory estimates checked against what the machine has free.

A request for more memory than the machine has would otherwise run until the kernel kills
it (exit 137, nothing saved).  The estimates count the arrays that grow with the request,
from the shapes the code allocates:

* the particle filter's world points, ``particles x pixels x 3`` float32 (12 bytes), and
  the per-pixel codes or log-densities of a frame, ``particles x pixels`` int64/float64
  (8 bytes): 20 bytes per particle-pixel;
* per particle, its pose, weights, resampling copies and KLD states: 256 bytes;
* the CIM lookup tables, when the caller passes their size (they are capped by the
  preset's ``lut.max_MiB`` anyway, and building past the cap is refused there);
* a cell of a sweep that draws a point set (``n_points``, the k-means check): the points,
  their blobs' centres and their noise, ``n_points x 3`` float64 each (72 bytes a point).

A sweep's cell is estimated from its settings, and for a setting it lacks from its kind's
defaults (what the cell reads then): :func:`sweep_cell_bytes`.  A sweep on this machine is
checked against the memory available here times its workers
(:func:`check_memory`); one on a cluster against each worker's ``memory_limit`` for the
cells its threads run at once (:func:`check_worker_memory`).

EM needs no such check: its kernels stream over the points with buffers of one row of
components per thread, so its memory grows with points + components, not their product.

They are lower bounds of the peak (the interpreter, the libraries and the data set come on
top), so a run refused is one that could not have finished.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from cimloc.errors import InputError

PARTICLE_PIXEL_BYTES = 20
PARTICLE_BYTES = 256
POINT_BYTES = 72


class ResourceError(InputError):
    """A request needs more memory than the machine has available."""


def available_memory() -> int | None:
    """Bytes of memory available to this process now (``MemAvailable``, within a cgroup limit), or None."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            return None
    try:  # a container's cgroup v2 limit
        with open("/sys/fs/cgroup/memory.max") as fh:
            limit = fh.read().strip()
        if limit != "max":
            with open("/sys/fs/cgroup/memory.current") as fh:
                avail = min(avail, int(limit) - int(fh.read().strip()))
    except (OSError, ValueError):
        pass
    return avail


def filter_bytes(n_particles: int, n_pixels: int, table_bytes: int = 0) -> int:
    """Estimated bytes of a particle filter with ``n_particles`` particles measuring ``n_pixels`` per frame."""
    K, N = int(n_particles), int(n_pixels)
    return K * N * PARTICLE_PIXEL_BYTES + K * PARTICLE_BYTES + int(table_bytes)


def _fmt(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n / 1e3:.1f} kB"


def check_memory(need: int, what: str, *, field: str | None = None) -> None:
    """Raise :class:`ResourceError` when ``need`` bytes exceed the memory available now."""
    avail = available_memory()
    if avail is not None and need > avail:
        raise ResourceError(
            f"{what} needs about {_fmt(need)} of memory, this machine has {_fmt(avail)} available; ask for less",
            field=field,
        )


def sweep_cell_bytes(settings: Mapping[str, Any], modes: tuple[str, ...], defaults: Mapping[str, Any]) -> int:
    """Estimated bytes of one cell of a sweep in ``modes``: ``settings``, else the kind's ``defaults``.

    The local mode's filter has ``particles`` measuring ``pixels``; the global mode's
    ``global_particles`` measure an eighth of them (at least 16, ``FilterConfig.for_global``);
    a cell with ``n_points`` holds that point set.  0 when the kind has none of these.
    """
    s = {**defaults, **settings}
    need = 0
    if "pixels" in s:
        px = int(s["pixels"])
        if "local" in modes and "particles" in s:
            need = filter_bytes(int(s["particles"]), px)
        if "global" in modes and "global_particles" in s:
            need = max(need, filter_bytes(int(s["global_particles"]), max(16, px // 8)))
    if "n_points" in s:
        need = max(need, int(s["n_points"]) * POINT_BYTES)
    return need


def check_worker_memory(need: int, workers: Mapping[str, Mapping[str, Any]], *, field: str | None = None) -> None:
    """Refuse when a worker's ``memory_limit`` cannot hold ``need`` bytes per cell for each of its threads.

    ``workers`` is ``client.scheduler_info()["workers"]``: per address, ``memory_limit``
    (bytes; 0 or missing: no limit) and ``nthreads``.
    """
    for addr, w in sorted(workers.items()):
        limit, threads = int(w.get("memory_limit") or 0), max(1, int(w.get("nthreads") or 1))
        if limit and threads * need > limit:
            raise ResourceError(
                f"worker {addr} runs {threads} cells at once, each needing about {_fmt(need)} of memory, "
                f"and has a memory limit of {_fmt(limit)}; ask for less",
                field=field,
            )
