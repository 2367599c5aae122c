"""ngspice netlists of the three-input floating-gate inverter (Fig. 3a) and running them.

The circuit is six transistors: three PMOS in series from VDD to the output and three
NMOS in series from the output to ground; input ``V_a`` (a = X, Y, Z) drives one NMOS and
one PMOS.  X sits next to the output in both stacks, Z next to the rails::

    vdd -- MP_X -- p1 -- MP_Y -- p2 -- MP_Z -- out -- MN_X -- n1 -- MN_Y -- n2 -- MN_Z -- 0

Each transistor's floating-gate charge is a threshold-voltage shift, BSIM4's instance
parameter ``delvto`` (it adds to ``vth0``).  The paper's programming of input a by D
(V_TH,n -> V_TH,n + D, V_TH,p -> V_TH,p - D, a magnitude) is ``delvto = +D`` on both the
NMOS and the PMOS of that input, because the PMOS ``vth0`` is negative.

ngspice runs as a subprocess in batch mode (``ngspice -b``) in a temporary folder; the
analyses write their vectors with ``wrdata`` and are read back as arrays.  Several
analyses go into one run (:class:`SpiceDeck`), which is what keeps characterization fast:
one process start for hundreds of sweeps.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cimloc.device.errors import DeviceInputError, ModelFileNotFound, NgspiceNotFound, SpiceError
from cimloc.device.pdk import corner_section, model_library_path, pdk_info

__all__ = [
    "SpiceError",
    "NgspiceNotFound",
    "ModelFileNotFound",
    "TRANSISTORS",
    "INPUTS",
    "InverterSpec",
    "SpiceDeck",
    "inverter_netlist",
    "run_ngspice",
    "ngspice_version",
    "ngspice_executable",
    "spice_number",
]

#: Transistor order of every per-transistor array (``delvto``, sensitivities).
TRANSISTORS: tuple[str, ...] = ("MN_X", "MN_Y", "MN_Z", "MP_X", "MP_Y", "MP_Z")
#: The three inputs, in the order of every per-input array.
INPUTS: tuple[str, ...] = ("X", "Y", "Z")


@dataclass(frozen=True)
class InverterSpec:
    """Design point of one three-input inverter.

    Parameters
    ----------
    vdd_V : float
        Supply voltage (V).
    w_m, l_m : float
        Width and drawn length of all six transistors (m).
    corner : str
        Process corner, ``"nom"``, ``"ff"`` or ``"ss"``.
    c_load_F : float
        Capacitance from the output node to ground (F): the column's output wire and what
        hangs on it.  Only transient analyses see it.
    delvto : sequence of 6 float
        Threshold-voltage shift of each transistor (V), in :data:`TRANSISTORS` order,
        BSIM4 sign convention (see the module docstring).
    pdk : str
        PDK name (only ``"freepdk45"``).
    temp_C : float
        Simulation temperature (degrees Celsius).
    model_file : str, optional
        Use this SPICE library instead of the one installed with the PDK package.
    """

    vdd_V: float = 1.0
    w_m: float = 90e-9
    l_m: float = 50e-9
    corner: str = "nom"
    c_load_F: float = 10e-15
    delvto: tuple = (0.0,) * 6
    pdk: str = "freepdk45"
    temp_C: float = 27.0
    model_file: str | None = None

    def __post_init__(self):
        d = np.asarray(self.delvto, dtype=float)
        if d.shape != (6,) or not np.all(np.isfinite(d)):
            raise DeviceInputError(
                f"expected 6 finite threshold shifts (V) ordered {list(TRANSISTORS)}, "
                f"got {np.asarray(self.delvto).tolist()!r}",
                field="delvto",
            )
        object.__setattr__(self, "delvto", tuple(float(x) for x in d))
        for name in ("vdd_V", "w_m", "l_m"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise DeviceInputError(f"must be a positive number, got {getattr(self, name)!r}", field=name)
            object.__setattr__(self, name, v)
        c = float(self.c_load_F)
        if not np.isfinite(c) or c < 0:
            raise DeviceInputError(f"must be >= 0 F, got {self.c_load_F!r}", field="c_load_F")
        object.__setattr__(self, "c_load_F", c)
        object.__setattr__(self, "corner", str(self.corner).lower())
        object.__setattr__(self, "pdk", str(self.pdk).lower())
        corner_section(self.pdk, self.corner)  # validates both

    def with_delvto(self, delvto) -> InverterSpec:
        """A copy with other threshold shifts."""
        return _replace(self, delvto=tuple(np.asarray(delvto, dtype=float)))

    def programmed(self, d_V: Sequence[float]) -> np.ndarray:
        """The ``delvto`` (6,) that programs input a by ``d_V[a]`` on top of this spec's shifts.

        V_TH,n -> V_TH,n + D and V_TH,p -> V_TH,p - D (magnitude) are both ``delvto = +D``.
        """
        d = np.asarray(d_V, dtype=float)
        if d.shape != (3,):
            raise DeviceInputError(f"expected 3 programming shifts (X, Y, Z), got shape {d.shape}", field="d_V")
        return np.asarray(self.delvto) + np.concatenate([d, d])


def _replace(spec: InverterSpec, **kw) -> InverterSpec:
    from dataclasses import replace

    return replace(spec, **kw)


def spice_number(x: float) -> str:
    """``x`` as a SPICE number with 10 significant digits."""
    return f"{float(x):.10g}"


def inverter_netlist(
    spec: InverterSpec,
    control: Sequence[str],
    sources: dict[str, str] | None = None,
    delvtos=None,
    title: str = "cimloc three-input floating-gate inverter",
    offsets=None,
) -> str:
    """The netlist of the Fig. 3a inverter (one or more copies) with a ``.control`` block.

    Copies share the three input sources and differ only in their threshold shifts; copy
    k has its own supply ``VDD_k`` (so its current is ``-i(vdd_k)``), nodes ``out_k``,
    ``p1_k`` ... and transistors ``MN_X_k`` ...  Many copies in one netlist let one DC
    sweep characterize many programmed or randomly offset inverters at once, which costs
    far less than one sweep per inverter.

    Parameters
    ----------
    spec : InverterSpec
        Design point.
    control : sequence of str
        ngspice control commands (analyses, ``alter``, ``wrdata``), run in order.
    sources : dict, optional
        Source description of inputs ``"X"``, ``"Y"``, ``"Z"`` (the text after the nodes,
        e.g. ``"dc 0.5 pulse(0 0.5 1n 0.1n 0.1n 1 2)"``); default ``dc VDD/2``.
    delvtos : array_like, shape (k, 6), optional
        Threshold shifts of each copy (V); default one copy with ``spec.delvto``.
    offsets : array_like, shape (k, 3), optional
        Per-copy input offsets (V): copy k's gates see ``V_a + offsets[k, a]``, through a DC
        source ``VO{a}_k`` in series with the shared input (so one shared sweep moves every
        copy around its own point, and one operating point puts every copy at its own
        input voltages).  Default: the gates hang on the shared inputs directly.

    Returns
    -------
    str
        The netlist text.
    """
    info = pdk_info(spec.pdk)
    lib = model_library_path(spec.pdk, spec.model_file)
    section = corner_section(spec.pdk, spec.corner)
    copies = _copies(spec, delvtos)
    offs = _offsets(offsets, len(copies))
    half = spice_number(spec.vdd_V / 2)
    src = {a: f"dc {half}" for a in INPUTS}
    src.update(sources or {})
    w, l = spice_number(spec.w_m), spice_number(spec.l_m)
    lines = [
        f"* {title}",
        f'.lib "{lib}" {section}',
        f".temp {spice_number(spec.temp_C)}",
        *(f"V{a} {a.lower()} 0 {src[a]}" for a in INPUTS),
    ]
    for k, d in enumerate(copies):
        dv = {t: spice_number(x) for t, x in zip(TRANSISTORS, d)}
        if offs is None:
            gx, gy, gz = "x", "y", "z"
        else:
            gx, gy, gz = (f"{a.lower()}_{k}" for a in INPUTS)
            lines += [f"VO{a}_{k} {a.lower()}_{k} {a.lower()} dc {spice_number(o)}" for a, o in zip(INPUTS, offs[k])]
        lines += [
            f"VDD_{k} vdd_{k} 0 dc {spice_number(spec.vdd_V)}",
            # PMOS stack from VDD to the output: drain gate source bulk
            f"MP_X_{k} p1_{k} {gx} vdd_{k} vdd_{k} {info.pmos} w={w} l={l} delvto={dv['MP_X']}",
            f"MP_Y_{k} p2_{k} {gy} p1_{k} vdd_{k} {info.pmos} w={w} l={l} delvto={dv['MP_Y']}",
            f"MP_Z_{k} out_{k} {gz} p2_{k} vdd_{k} {info.pmos} w={w} l={l} delvto={dv['MP_Z']}",
            # NMOS stack from the output to ground
            f"MN_X_{k} out_{k} {gx} n1_{k} 0 {info.nmos} w={w} l={l} delvto={dv['MN_X']}",
            f"MN_Y_{k} n1_{k} {gy} n2_{k} 0 {info.nmos} w={w} l={l} delvto={dv['MN_Y']}",
            f"MN_Z_{k} n2_{k} {gz} 0 0 {info.nmos} w={w} l={l} delvto={dv['MN_Z']}",
        ]
        if spec.c_load_F > 0:
            lines.append(f"CL_{k} out_{k} 0 {spice_number(spec.c_load_F)}")
    # Gear integration: trapezoidal integration rings on the stiff output node.
    lines += [
        ".options method=gear",
        ".control",
        "set wr_singlescale",
        "set wr_vecnames",
        *control,
        "quit",
        ".endc",
        ".end",
    ]
    return "\n".join(lines) + "\n"


def _copies(spec: InverterSpec, delvtos) -> np.ndarray:
    if delvtos is None:
        return np.asarray(spec.delvto, dtype=float)[None]
    d = np.atleast_2d(np.asarray(delvtos, dtype=float))
    if d.ndim != 2 or d.shape[1] != 6 or len(d) == 0 or not np.all(np.isfinite(d)):
        raise DeviceInputError(
            f"expected a (k, 6) array of finite threshold shifts (V), got shape {np.shape(delvtos)}", field="delvtos"
        )
    return d


def _offsets(offsets, n_copies: int) -> np.ndarray | None:
    if offsets is None:
        return None
    o = np.atleast_2d(np.asarray(offsets, dtype=float))
    if o.shape != (n_copies, 3) or not np.all(np.isfinite(o)):
        raise DeviceInputError(
            f"expected a ({n_copies}, 3) array of finite input offsets (V), got shape {np.shape(offsets)}",
            field="offsets",
        )
    return o


#: Vectors per ``wrdata`` command (ngspice's command lines are not unbounded).
_VECTORS_PER_FILE = 40


@dataclass
class SpiceDeck:
    """A batch of analyses on one or more copies of the inverter, run by one ngspice process.

    Methods add ngspice commands; those that produce data return the name under which
    :meth:`run` returns the table: column 0 is the analysis' scale, then, per copy, the
    supply current (A, positive from VDD into the stack), then for :meth:`op` and
    :meth:`tran` the output voltage of each copy.

    Parameters
    ----------
    spec : InverterSpec
        Design point.
    sources : dict, optional
        Input source descriptions (see :func:`inverter_netlist`).
    delvtos : array_like, shape (k, 6), optional
        Threshold shifts of the copies; default one copy with ``spec.delvto``.
    offsets : array_like, shape (k, 3), optional
        Per-copy input offsets (V), see :func:`inverter_netlist`.

    Examples
    --------
    >>> deck = SpiceDeck(InverterSpec())                         # doctest: +SKIP
    >>> k = deck.dc("X", 0.0, 1.0, 0.005)                        # doctest: +SKIP
    >>> v, i = deck.run()[k].T                                   # doctest: +SKIP
    """

    spec: InverterSpec
    sources: dict = field(default_factory=dict)
    delvtos: np.ndarray | None = None
    offsets: np.ndarray | None = None
    commands: list = field(default_factory=list)
    outputs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.delvtos = _copies(self.spec, self.delvtos)
        self.offsets = _offsets(self.offsets, len(self.delvtos))

    @property
    def n_copies(self) -> int:
        """Number of inverter copies in the netlist."""
        return len(self.delvtos)

    def _write(self, prefix: str, vectors: list[str], n_current: int) -> str:
        name = f"{prefix}{len(self.outputs):05d}"
        files = []
        for j in range(0, len(vectors), _VECTORS_PER_FILE):
            f = f"{name}_{j // _VECTORS_PER_FILE:03d}"
            self.commands.append(f"wrdata {f}.txt {' '.join(vectors[j : j + _VECTORS_PER_FILE])}")
            files.append(f)
        self.outputs[name] = (files, n_current)
        return name

    def _currents(self) -> list[str]:
        return [f"i(vdd_{k})" for k in range(self.n_copies)]

    def _vouts(self) -> list[str]:
        return [f"v(out_{k})" for k in range(self.n_copies)]

    def set_inputs(self, v_V: Sequence[float]) -> None:
        """Set the DC value of inputs X, Y, Z (V) for what follows."""
        v = np.asarray(v_V, dtype=float)
        if v.shape != (3,):
            raise DeviceInputError(f"expected 3 input voltages, got shape {v.shape}", field="v_V")
        self.commands += [f"alter v{a.lower()} dc={spice_number(x)}" for a, x in zip(INPUTS, v)]

    def dc(
        self,
        inp: str,
        start_V: float,
        stop_V: float,
        step_V: float,
        inp2: str | None = None,
        start2_V: float = 0.0,
        stop2_V: float = 0.0,
        step2_V: float = 1.0,
    ) -> str:
        """DC sweep of input ``inp`` (outer sweep ``inp2`` optional); table ``[v, I_0 .. I_k-1]``.

        With two sweeps the rows run over ``inp`` fastest.
        """
        cmd = f"dc v{_check_input(inp).lower()} {spice_number(start_V)} {spice_number(stop_V)} {spice_number(step_V)}"
        if inp2 is not None:
            cmd += (
                f" v{_check_input(inp2).lower()} {spice_number(start2_V)} {spice_number(stop2_V)} "
                f"{spice_number(step2_V)}"
            )
        self.commands.append(cmd)
        return self._write("dc", self._currents(), self.n_copies)

    def op(self) -> str:
        """Operating point; one row ``[scale, I_0 .. I_k-1, Vout_0 .. Vout_k-1]``."""
        self.commands.append("op")
        return self._write("op", self._currents() + self._vouts(), self.n_copies)

    def tran(self, tstep_s: float, tstop_s: float, tmax_s: float | None = None) -> str:
        """Transient analysis; table ``[t, I_0 .. I_k-1, Vout_0 .. Vout_k-1]``."""
        cmd = f"tran {spice_number(tstep_s)} {spice_number(tstop_s)}"
        if tmax_s is not None:
            cmd += f" 0 {spice_number(tmax_s)}"
        self.commands.append(cmd)
        return self._write("tran", self._currents() + self._vouts(), self.n_copies)

    def netlist(self) -> str:
        """The netlist this deck runs."""
        return inverter_netlist(self.spec, self.commands, self.sources, self.delvtos, offsets=self.offsets)

    def run(self, timeout_s: float = 120.0) -> dict[str, np.ndarray]:
        """Run all analyses in one ngspice process; ``{name: table}`` (see the class docstring)."""
        files = [f for fs, _ in self.outputs.values() for f in fs]
        raw = run_ngspice(self.netlist(), timeout_s=timeout_s, outputs=files)
        tables = {}
        for name, (fs, n_current) in self.outputs.items():
            parts = [raw[f] for f in fs]
            rows = {p.shape[0] for p in parts}
            if len(rows) != 1:
                raise SpiceError(f"ngspice tables of {name!r} have different lengths {sorted(rows)}")
            table = np.hstack([parts[0][:, :1]] + [p[:, 1:] for p in parts])
            # ngspice's branch current flows into the source's + node: negate for VDD's output.
            table[:, 1 : 1 + n_current] *= -1.0
            tables[name] = table
        return tables


def _check_input(inp: str) -> str:
    s = str(inp).upper()
    if s not in INPUTS:
        raise DeviceInputError(f"unknown input {inp!r}; expected one of X, Y, Z", field="input")
    return s


def ngspice_executable(executable: str | os.PathLike | None = None) -> str:
    """Path of the ngspice executable (``executable``, ``$CIMLOC_NGSPICE`` or ``ngspice`` on PATH).

    Raises
    ------
    NgspiceNotFound
        With a hint on how to install it.
    """
    exe = os.fspath(executable) if executable is not None else os.environ.get("CIMLOC_NGSPICE", "ngspice")
    found = shutil.which(exe)
    if found is None:
        raise NgspiceNotFound(
            f"ngspice executable {exe!r} not found; install it (Debian/Ubuntu: "
            "'apt-get install ngspice', or 'make sysdeps') or set CIMLOC_NGSPICE"
        )
    return found


_ERROR_LINE = re.compile(
    r"^\s*(error\b.*|.*\berror:.*|.*simulation interrupted.*|.*timestep too small.*"
    r"|.*singular matrix.*|.*no such (device|vector).*)$",
    re.IGNORECASE,
)


def run_ngspice(
    netlist: str, timeout_s: float = 120.0, outputs: Sequence[str] = (), executable: str | os.PathLike | None = None
) -> dict[str, np.ndarray]:
    """Run ``netlist`` with ``ngspice -b`` in a temporary folder and read its ``wrdata`` tables.

    Parameters
    ----------
    netlist : str
        Complete netlist; its ``.control`` block writes ``wrdata NAME.txt ...`` files.
    timeout_s : float
        Wall-clock limit (s); the process is killed when it is exceeded.
    outputs : sequence of str
        Names of the tables to read back (``NAME`` of ``NAME.txt``).
    executable : path, optional
        ngspice executable (see :func:`ngspice_executable`).

    Returns
    -------
    dict
        ``{name: 2-D float array}``; the first column is the analysis' scale.

    Raises
    ------
    NgspiceNotFound
        No ngspice executable.
    SpiceError
        Timeout, a non-zero exit status, error lines in ngspice's output, or a missing
        or unreadable table; the message quotes ngspice's own error lines.
    """
    exe = ngspice_executable(executable)
    with tempfile.TemporaryDirectory(prefix="cimloc-ngspice-") as tmp:
        tmp_path = Path(tmp)
        (tmp_path / "circuit.cir").write_text(netlist)
        try:
            proc = subprocess.run(
                [exe, "-b", "circuit.cir"],
                cwd=tmp_path,
                capture_output=True,
                text=True,
                timeout=timeout_s,
                env=_ngspice_env(),
            )
        except subprocess.TimeoutExpired:
            raise SpiceError(f"ngspice did not finish within {timeout_s:g} s") from None
        except OSError as exc:
            raise NgspiceNotFound(f"cannot start ngspice {exe!r}: {exc}") from None
        log = proc.stdout + "\n" + proc.stderr
        errors = _error_lines(log)
        if proc.returncode != 0 or errors:
            detail = " | ".join(errors[:8]) or log.strip()[-600:]
            raise SpiceError(f"ngspice failed (exit status {proc.returncode}): {detail}")
        tables = {}
        for name in outputs:
            tables[name] = _read_wrdata(tmp_path / f"{name}.txt", log)
    return tables


def _error_lines(log: str) -> list[str]:
    """ngspice's error lines, each with the two lines that follow it (they name the culprit)."""
    lines = [ln.strip() for ln in log.splitlines()]
    keep: list[str] = []
    for k, ln in enumerate(lines):
        if _ERROR_LINE.match(ln) or ln.lower().startswith("warning, can't find model"):
            for x in lines[k : k + 3]:
                if x and x not in keep:
                    keep.append(x)
    return keep


def _ngspice_env() -> dict:
    # One OpenMP thread: a six-transistor circuit gains nothing from BSIM4's parallel
    # device evaluation, and spinning threads only slow a shared machine down.
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _read_wrdata(path: Path, log: str) -> np.ndarray:
    if not path.is_file():
        raise SpiceError(f"ngspice wrote no table {path.name!r}; its output ended with: {log.strip()[-400:]}")
    try:
        data = np.loadtxt(path, skiprows=1, ndmin=2)
    except ValueError as exc:
        raise SpiceError(f"cannot read ngspice table {path.name!r}: {exc}") from None
    if data.size == 0 or not np.all(np.isfinite(data)):
        raise SpiceError(f"ngspice table {path.name!r} is empty or holds non-finite values")
    return data


def ngspice_version(executable: str | os.PathLike | None = None, timeout_s: float = 20.0) -> str:
    """The ngspice version string, e.g. ``"ngspice-39"``."""
    exe = ngspice_executable(executable)
    try:
        proc = subprocess.run([exe, "-v"], capture_output=True, text=True, timeout=timeout_s)
    except (subprocess.TimeoutExpired, OSError) as exc:
        raise SpiceError(f"cannot ask ngspice for its version: {exc}") from None
    m = re.search(r"ngspice-?\s*([0-9][0-9.+\w-]*)", proc.stdout + proc.stderr)
    return f"ngspice-{m.group(1)}" if m else "ngspice (unknown version)"
