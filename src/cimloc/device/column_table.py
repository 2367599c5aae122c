"""The column model of card format 4: the circuit's ln current on a 3-D grid, translated by programming.

A column programmed by pair shifts ``D`` (``delvto = +D`` on both transistors of each input) behaves, to first
order, like the unprogrammed column with its gates moved by ``D``.  The rest (what a threshold shift does beyond a
gate shift: mobility degradation, the body effect of the stacked transistors, DIBL) is a smooth function of ``D`` at
a fixed offset ``u = V - D`` from the shifts.  The model is therefore

    ln I_D(V) = sum_t D^e_t  T_t(u),    u = V - D,

the monomials ``D^e_t`` of :data:`TABLE_TERMS` (1 and D_a .. D_a^4: a quartic in each shift, without cross terms
between the inputs, which did not improve the held-out error, docs/hardware-validation.md) and ``T_t`` tables over a
regular grid of ``u`` with trilinear interpolation between the nodes.  The tables come from ngspice
(:func:`shifted_grid_currents`): the column at thirteen pair shifts (0, and +-d/2, +-d on each input), each sampled
at ``V = u + D`` on the grid; the card stores these samples (``ln_i``), and the thirteen monomials at these shifts
are solved for the thirteen tables when it is read (exact at the sampled shifts).

No separable form: where along one input the current falls depends on the other two, as in the circuit.  The leakage
floor is in the samples (what the stack conducts far from the peak); samples at or below ngspice's absolute
tolerance (``floor_A``) are set to it.
"""

from __future__ import annotations

import base64
import functools
import lzma
import zlib
from dataclasses import dataclass

import numpy as np

from cimloc.device.errors import DeviceInputError
from cimloc.errors import FormatError

__all__ = [
    "ColumnTable",
    "TABLE_TERMS",
    "TABLE_SHIFT_V",
    "table_features",
    "table_nodes",
    "table_shifts",
    "shifted_grid_currents",
    "table_coefficients",
    "measure_column_table",
    "table_grid",
    "table_from_currents",
    "quantize_ln_i",
    "TABLE_QUANTUM",
    "sample_errors",
    "TABLE_ANALYSIS",
    "trilinear",
]

#: Monomials of the pair shifts (D_X, D_Y, D_Z) the tables multiply: 1, then D_a^p, p = 1 .. 4, input a (exponents).
TABLE_TERMS = ((0, 0, 0),) + tuple(tuple(p if b == a else 0 for b in range(3)) for p in (1, 2, 3, 4) for a in range(3))
#: The largest pair shift ``d`` (V) of the columns the tables are solved from (peaks over 0 .. 1 V need ~+-0.45 V).
TABLE_SHIFT_V = 0.4
#: Grid of the tables (V): ``u = V - D`` from -0.5 to 1.5 V in 50 mV steps, enough for inputs over [0, VDD] = [0, 1]
#: V and shifts up to +-0.5 V; the interpolation error at this step is in the docs.
TABLE_LO_V, TABLE_STEP_V, TABLE_NODES = -0.5, 0.05, 41
#: The analysis behind a card's table, as its ``meta.column_table`` records it.
TABLE_ANALYSIS = (
    "ln I on the grid u = V - D of column_table (nodes lo_V + i step_V per input): for each of the "
    "pair shifts D of column_table.shifts_V (0, +-d/2 and +-d on each input), one copy of the inverter "
    "per u_Z node (input offsets D + (0, 0, u_Z), delvto = +D on both transistors of each input), one "
    "ngspice run per shift of 'dc vx <lo> <hi> <step> vy <lo> <hi> <step>'; currents below floor_A set to "
    "it; the tables of column_table.terms are solved from these samples when the card is read"
)
#: Currents at or below ngspice's absolute tolerance (ABSTOL, 1 pA) are not resolved and set to it.
TABLE_FLOOR_A = 1e-12
#: Step (nats) to which the samples ``ln_i`` are rounded and stored: integers of 1/256 nat (a 0.1 %
#: current step, below ngspice's relative tolerance) in int16 hold the floor ln 1 pA = -27.6 to ln 0.1 mA
#: = -9.2 with room, and every value the older float16 cards hold below -4 (multiples of 1/128 there).
TABLE_QUANTUM = 1.0 / 256.0
#: How a card's ``column_table.ln_i`` is stored, by ``encoding``: the dtype it names.  ``delta3+lzma+base64``
#: (written): the samples in units of ``quantum`` as little-endian int16, differenced along the last axis
#: (u_Z, first value kept), xz-compressed, base64; ``zlib+base64`` (read, the first format 4 cards): float16.
TABLE_ENCODINGS = {"delta3+lzma+base64": "<i2", "zlib+base64": "<f2"}


def table_nodes(step_V: float) -> int:
    """Nodes per input of a grid at ``step_V`` (V) over the shipped grid's -0.5 .. 1.5 V, which it must divide."""
    k = (TABLE_NODES - 1) * TABLE_STEP_V / step_V if isinstance(step_V, (int, float)) and step_V > 0 else np.nan
    if not (np.isfinite(k) and abs(k - round(k)) < 1e-6 and 2 <= round(k) <= 400):
        msg = f"expected a step that divides the table's 2 V span into 2 to 400 steps, got {step_V!r}"
        raise DeviceInputError(msg, field="--table-step")
    return int(round(k)) + 1


def table_features(D) -> np.ndarray:
    """The monomials :data:`TABLE_TERMS` of pair shifts ``D`` (..., 3): (..., 7)."""
    D = np.asarray(D, dtype=float)
    return np.stack([D[..., 0] ** a * D[..., 1] ** b * D[..., 2] ** c for a, b, c in TABLE_TERMS], axis=-1)


def table_shifts(d_V: float = TABLE_SHIFT_V) -> np.ndarray:
    """The thirteen pair shifts (13, 3) the tables are solved from: 0, then +-d/2 and +-d on each input."""
    rows = [np.zeros(3)]
    for a in range(3):
        for s in (0.5, -0.5, 1.0, -1.0):
            e = np.zeros(3)
            e[a] = s * d_V
            rows.append(e)
    return np.array(rows)


def shifted_grid_currents(spec, D, lin_V, timeout_s: float = 3000.0, workers: int | None = None) -> np.ndarray:
    """ngspice: supply current (A) of the column programmed by ``D[k]`` at ``V = u + D[k]``, u on ``lin_V^3``.

    Per shift one run: a copy of the inverter per grid value of ``u_Z`` (input offsets
    ``D + (0, 0, u_Z)``, ``delvto = +D`` on both transistors of each input), a nested DC
    sweep of ``V_X`` (inner) and ``V_Y`` over ``lin_V``; ``workers`` runs at a time
    (default: the CPU count).  Returns (k, n, n, n), indexed ``[shift, u_X, u_Y, u_Z]``.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    D = np.atleast_2d(np.asarray(D, dtype=float))
    lin = np.asarray(lin_V, dtype=float)
    with ThreadPoolExecutor(max_workers=max(1, int(workers or os.cpu_count() or 1))) as pool:
        return np.stack(list(pool.map(lambda d: _shifted_grid(spec, d, lin, timeout_s), D)))


def _shifted_grid(spec, d, lin, timeout_s: float) -> np.ndarray:
    """One shift of :func:`shifted_grid_currents`: (n, n, n)."""
    from cimloc.device.errors import SpiceError
    from cimloc.device.spice import SpiceDeck

    n = len(lin)
    offs = np.repeat(d[None], n, axis=0)
    offs[:, 2] += lin
    deck = SpiceDeck(spec, delvtos=np.tile(np.concatenate([d, d]), (n, 1)), offsets=offs)
    deck.set_inputs([0.0, 0.0, 0.0])
    step = float(lin[1] - lin[0])
    stop = float(lin[-1]) + 0.25 * step  # rounding of the step must not drop the last sample
    name = deck.dc("X", float(lin[0]), stop, step, "Y", float(lin[0]), stop, step)
    t = deck.run(timeout_s)[name]
    if t.shape[0] != n * n:
        raise SpiceError(f"column table: ngspice returned {t.shape[0]} points, expected {n * n}")
    return t[:, 1:].reshape(n, n, n).transpose(1, 0, 2)  # rows: x fastest, then y; copies: z


def table_coefficients(D, ln_i) -> np.ndarray:
    """The coefficient tables (T, n, n, n) of :data:`TABLE_TERMS` from ln I samples ``ln_i`` (T, n, n, n) at shifts
    ``D`` (T, 3): solves ``sum_t D_k^e_t T_t = ln_i[k]`` at every grid node (exact at the sampled shifts)."""
    F = table_features(np.asarray(D, dtype=float))
    if F.shape != (len(TABLE_TERMS),) * 2 or not np.linalg.cond(F) < 1e8:
        raise DeviceInputError(
            f"expected {len(TABLE_TERMS)} shifts that fix the table terms, got {np.shape(D)}", field="shifts_V"
        )
    a = np.asarray(ln_i, dtype=float)
    return np.linalg.solve(F, a.reshape(len(a), -1)).reshape(a.shape)


def trilinear(T, lo_V: float, step_V: float, u) -> np.ndarray:
    """Trilinear interpolation of the grid values ``T`` (..., n, n, n) at points ``u`` (P, 3) -> (..., P).

    Nodes at ``lo_V + i step_V``; points outside the grid extrapolate the outermost cells linearly.
    """
    T = np.asarray(T)
    n = T.shape[-1]
    pos = (np.asarray(u, dtype=float) - lo_V) / step_V
    i = np.clip(np.floor(pos), 0, n - 2).astype(np.int64)
    w = pos - i
    ix, iy, iz = i.T
    wx, wy, wz = w.T

    def at(dx, dy, dz):
        return T[..., ix + dx, iy + dy, iz + dz]

    c00 = at(0, 0, 0) + wx * (at(1, 0, 0) - at(0, 0, 0))
    c10 = at(0, 1, 0) + wx * (at(1, 1, 0) - at(0, 1, 0))
    c01 = at(0, 0, 1) + wx * (at(1, 0, 1) - at(0, 0, 1))
    c11 = at(0, 1, 1) + wx * (at(1, 1, 1) - at(0, 1, 1))
    c0 = c00 + wy * (c10 - c00)
    c1 = c01 + wy * (c11 - c01)
    return c0 + wz * (c1 - c0)


@dataclass(frozen=True)
class ColumnTable:
    """ln I of a programmed column on a grid of input offsets (see the module docstring).

    Attributes
    ----------
    lo_V, step_V : float
        First node and spacing of the grid on every input (V): nodes ``lo_V + i step_V``,
        ``i = 0 .. n - 1``, of ``u = V - D``.
    shifts_V : numpy.ndarray, shape (T, 3)
        Pair shifts of the sampled columns (:func:`table_shifts`).
    ln_i : numpy.ndarray, shape (T, n, n, n), float32
        ln I (ln A) of the column programmed by ``shifts_V[k]`` at ``V = u + shifts_V[k]``,
        integers of :data:`TABLE_QUANTUM` as the card stores them (:func:`quantize_ln_i`).
    floor_A : float
        Currents at or below it (ngspice's absolute tolerance) were set to it before the log.
    """

    lo_V: float
    step_V: float
    shifts_V: np.ndarray
    ln_i: np.ndarray
    floor_A: float

    @property
    def n(self) -> int:
        """Nodes per input."""
        return int(self.ln_i.shape[-1])

    @property
    def hi_V(self) -> float:
        """Last node of the grid (V)."""
        return self.lo_V + (self.n - 1) * self.step_V

    @functools.cached_property
    def coefficients(self) -> np.ndarray:
        """The tables ``T_t`` (T, n, n, n) of :data:`TABLE_TERMS` (:func:`table_coefficients`), float64."""
        return table_coefficients(self.shifts_V, self.ln_i)

    def combined(self, D) -> np.ndarray:
        """The table of ln I (ln A) over ``u`` of the column programmed by ``D`` (3,): (n, n, n), float64."""
        return np.tensordot(table_features(np.asarray(D, dtype=float)), self.coefficients, axes=(0, 0))

    def log_current(self, v_V, D, offset_V=None) -> np.ndarray:
        """ln I (ln A) at inputs ``v_V`` (..., P, 3) of columns programmed by ``D`` (..., 3).

        The grid is read at ``u = V - offset_V`` (default ``D``: the nominal column; an
        ``offset_V`` of ``D`` plus a peak move from programming errors or variability
        translates the column with its peak).
        """
        v = np.asarray(v_V, dtype=float)
        D = np.asarray(D, dtype=float)
        off = D if offset_V is None else np.asarray(offset_V, dtype=float)
        lead = v.shape[:-2]
        Ds = np.broadcast_to(D, lead + (3,)).reshape(-1, 3)
        offs = np.broadcast_to(off, lead + (3,)).reshape(-1, 3)
        vv = v.reshape(-1, v.shape[-2], 3)
        out = np.empty(vv.shape[:2])
        for c in range(len(vv)):
            out[c] = trilinear(self.combined(Ds[c]), self.lo_V, self.step_V, vv[c] - offs[c])
        return out.reshape(v.shape[:-1])

    @functools.cached_property
    def _ln_i_b64(self) -> str:
        """``ln_i`` in the encoding ``delta3+lzma+base64`` (:data:`TABLE_ENCODINGS`; seconds of xz at its
        strongest preset, so kept; a table read in this encoding keeps the text it was read from)."""
        a = np.asarray(self.ln_i, dtype=float)
        q = np.rint(a / TABLE_QUANTUM)
        if not np.array_equal(q * TABLE_QUANTUM, a) or np.abs(q).max(initial=0) > np.iinfo(np.int16).max:
            raise DeviceInputError(
                f"ln_i holds values that are not int16 multiples of {TABLE_QUANTUM!r} nats: round them with "
                "quantize_ln_i",
                field="column_table.ln_i",
            )
        delta = np.diff(q.astype(np.int64), axis=-1, prepend=0)
        if np.abs(delta).max(initial=0) > np.iinfo(np.int16).max:
            raise DeviceInputError("ln_i changes by more than int16 holds between nodes", field="column_table.ln_i")
        raw = np.ascontiguousarray(delta, dtype="<i2").tobytes()
        return base64.b64encode(lzma.compress(raw, preset=9 | lzma.PRESET_EXTREME)).decode("ascii")

    def to_dict(self) -> dict:
        """JSON-ready: grid, shifts, terms, and the samples in the encoding ``delta3+lzma+base64``
        (:data:`TABLE_ENCODINGS`); refuses samples that are not integers of :data:`TABLE_QUANTUM` (it
        could not store them exactly: :func:`quantize_ln_i` rounds them)."""
        return {
            "lo_V": self.lo_V,
            "step_V": self.step_V,
            "n": self.n,
            "shifts_V": np.asarray(self.shifts_V, dtype=float).tolist(),
            "terms": [list(t) for t in TABLE_TERMS],
            "floor_A": self.floor_A,
            "dtype": "<i2",
            "quantum": TABLE_QUANTUM,
            "encoding": "delta3+lzma+base64",
            "ln_i": self._ln_i_b64,
        }

    @classmethod
    def from_card(cls, d: dict, path=None) -> ColumnTable | None:
        """The table of card dictionary ``d``; ``None`` for a format 3 card (its columns are the separable fit)."""
        if d.get("format_version") == 3:
            return None
        if "column_table" not in d:
            raise FormatError("missing", path=path, field="column_table")
        return cls.from_dict(d["column_table"], path=path)

    @classmethod
    def from_dict(cls, d, path=None, field: str = "column_table") -> ColumnTable:
        """Read :meth:`to_dict` output, refusing a malformed one with a :class:`~cimloc.errors.FormatError`."""

        def bad(what, sub=""):
            return FormatError(what, path=path, field=f"{field}{'.' + sub if sub else ''}")

        if not isinstance(d, dict):
            raise bad(f"expected a JSON object, got {type(d).__name__}")
        for k in ("lo_V", "step_V", "n", "shifts_V", "terms", "floor_A", "dtype", "encoding", "ln_i"):
            if k not in d:
                raise bad("missing", k)
        if d["terms"] != [list(t) for t in TABLE_TERMS]:
            raise bad(f"terms {d['terms']!r} are not {[list(t) for t in TABLE_TERMS]}", "terms")
        enc = d["encoding"]
        if not isinstance(enc, str) or enc not in TABLE_ENCODINGS:
            raise bad(f"expected one of {sorted(TABLE_ENCODINGS)}, got {enc!r}", "encoding")
        if d["dtype"] != TABLE_ENCODINGS[enc]:
            raise bad(f"expected {TABLE_ENCODINGS[enc]!r} in {enc!r}, got {d['dtype']!r}", "dtype")
        n = d["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise bad(f"expected an integer >= 2, got {n!r}", "n")
        for k in ("lo_V", "step_V", "floor_A"):
            x = d[k]
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x) or (k != "lo_V" and x <= 0):
                raise bad(f"expected a finite{'' if k == 'lo_V' else ' positive'} number, got {x!r}", k)
        T = len(TABLE_TERMS)
        try:
            D = np.asarray(d["shifts_V"], dtype=float)
        except (TypeError, ValueError):
            D = None
        if D is None or D.shape != (T, 3) or not np.all(np.isfinite(D)):
            raise bad(f"expected ({T}, 3) finite pair shifts (V)", "shifts_V")
        a = _decode_ln_i(d, enc, (T, n, n, n), bad)
        if not np.all(np.isfinite(a)):
            raise bad("holds non-finite values", "ln_i")
        out = cls(float(d["lo_V"]), float(d["step_V"]), D, a, float(d["floor_A"]))
        if enc == "delta3+lzma+base64" and d["quantum"] == TABLE_QUANTUM:
            out.__dict__["_ln_i_b64"] = d["ln_i"]  # it decodes to ln_i: written back as read
        try:
            _ = out.coefficients
        except DeviceInputError:
            raise bad("the shifts do not fix the table terms", "shifts_V") from None
        return out


def _decode_ln_i(d: dict, enc: str, shape: tuple, bad) -> np.ndarray:
    """The samples ``d["ln_i"]`` of a table dictionary in encoding ``enc`` (:data:`TABLE_ENCODINGS`), float32."""
    if enc == "zlib+base64":
        unpack, what = zlib.decompress, "float16"
    else:
        unpack, what = lzma.decompress, "int16"
        qu = d.get("quantum")
        if isinstance(qu, bool) or not isinstance(qu, (int, float)) or not np.isfinite(qu) or qu <= 0:
            raise bad(f"expected a finite positive number (nats), got {qu!r}", "quantum")
    try:
        raw = unpack(base64.b64decode(d["ln_i"], validate=True))
    except (TypeError, ValueError, zlib.error, lzma.LZMAError):
        raise bad(f"not {enc.rsplit('+', 2)[-2]}-compressed base64", "ln_i") from None
    if len(raw) != 2 * int(np.prod(shape)):  # both 2 bytes a sample
        raise bad(f"holds {len(raw)} bytes, expected {2 * int(np.prod(shape))} for {shape} {what}", "ln_i")
    if enc == "zlib+base64":
        return np.frombuffer(raw, dtype="<f2").reshape(shape).astype(np.float32)
    q = np.cumsum(np.frombuffer(raw, dtype="<i2").reshape(shape).astype(np.int64), axis=-1)
    return (q * float(qu)).astype(np.float32)


def quantize_ln_i(ln_i) -> np.ndarray:
    """ln I samples rounded to integers of :data:`TABLE_QUANTUM` (nats), float32, as a card stores them."""
    return (np.rint(np.asarray(ln_i, dtype=float) / TABLE_QUANTUM) * TABLE_QUANTUM).astype(np.float32)


def measure_column_table(
    spec,
    d_V: float = TABLE_SHIFT_V,
    lo_V: float = TABLE_LO_V,
    step_V: float = TABLE_STEP_V,
    n: int = TABLE_NODES,
    workers: int | None = None,
) -> ColumnTable:
    """The :class:`ColumnTable` of ``spec`` from ngspice (:func:`shifted_grid_currents` at :func:`table_shifts`,
    ``workers`` runs at a time)."""
    D = table_shifts(d_V)
    i_A = shifted_grid_currents(spec, D, table_grid(lo_V, step_V, n), workers=workers)
    return table_from_currents(i_A, D, lo_V, step_V)


def table_grid(lo_V: float = TABLE_LO_V, step_V: float = TABLE_STEP_V, n: int = TABLE_NODES) -> np.ndarray:
    """The nodes of the table's grid on each input (V)."""
    return np.round(lo_V + step_V * np.arange(n), 9)


def table_from_currents(i_A, D, lo_V: float = TABLE_LO_V, step_V: float = TABLE_STEP_V) -> ColumnTable:
    """The :class:`ColumnTable` of the currents ``i_A`` (T, n, n, n) (A) that :func:`shifted_grid_currents`
    measured at shifts ``D`` on :func:`table_grid`: floored at :data:`TABLE_FLOOR_A`, ln, rounded to the stored
    quantum (so that a card in memory and the card read back are the same)."""
    ln_i = np.log(np.maximum(np.asarray(i_A, dtype=float), TABLE_FLOOR_A))
    return ColumnTable(float(lo_V), float(step_V), np.asarray(D, dtype=float), quantize_ln_i(ln_i), TABLE_FLOOR_A)


def sample_errors(table: ColumnTable, samples: dict) -> dict:
    """The column table's log10 error against the programmed columns of ``samples`` (:func:`column_samples`,
    which the table is not made from): RMS, mean and largest over the samples with a positive current."""
    v = np.asarray(samples["v_V"], dtype=float)
    i = np.asarray(samples["i_A"], dtype=float)
    ok = i > 0
    err = (table.log_current(v, np.asarray(samples["d_V"], dtype=float)) - np.log(np.where(ok, i, 1.0))) / np.log(10.0)
    e = err[ok]
    return {
        "on": "curves.column_samples",
        "rms_log10": float(np.sqrt(np.mean(e * e))),
        "mean_log10": float(e.mean()),
        "max_log10": float(np.abs(e).max()),
        "n_points": int(e.size),
    }
