"""Field checks of device-card JSON, each failure a :class:`~cimloc.errors.FormatError` naming the file and field."""

from __future__ import annotations

import math

import numpy as np

from cimloc.errors import FormatError

__all__ = ["Validator", "check_format_version"]


class Validator:
    """Field checks with messages naming the file and the field."""

    def __init__(self, d: dict, path):
        self.d, self.path = d, path

    def _get(self, name):
        if name not in self.d:
            raise FormatError("missing", path=self.path, field=name)
        return self.d[name]

    def string(self, name) -> str:
        x = self._get(name)
        if not isinstance(x, str) or not x:
            raise FormatError(f"expected a non-empty string, got {x!r}", path=self.path, field=name)
        return x

    def number(self, name, lo: float | None = None, strict: bool = True) -> float:
        x = self._get(name)
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise FormatError(f"expected a finite number, got {x!r}", path=self.path, field=name)
        if lo is not None and (x <= lo if strict else x < lo):
            raise FormatError(
                f"expected a number {'>' if strict else '>='} {lo:g}, got {x!r}", path=self.path, field=name
            )
        return float(x)

    def array(self, name, shape, positive: bool = False) -> np.ndarray:
        x = self._get(name)
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise FormatError(
                f"expected numbers of shape {shape}, got {str(x)[:60]!r}", path=self.path, field=name
            ) from None
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise FormatError(
                f"expected finite numbers of shape {shape}, got shape {a.shape}", path=self.path, field=name
            )
        if positive and np.any(a <= 0):
            raise FormatError(f"expected positive numbers, got {a.tolist()}", path=self.path, field=name)
        return a

    def peak_poly(self, name) -> dict:
        from cimloc.device.column_fit import PEAK_POLY_TERMS

        x = self._get(name)
        if not isinstance(x, dict):
            raise FormatError(f"expected a JSON object, got {type(x).__name__}", path=self.path, field=name)
        if [list(t) for t in PEAK_POLY_TERMS] != x.get("terms"):
            raise FormatError(f"terms {x.get('terms')!r} are not {list(PEAK_POLY_TERMS)}", path=self.path, field=name)
        sub = Validator(x, self.path)
        for key, shape in (("peak_coef", (3, len(PEAK_POLY_TERMS))), ("ln_ipeak_coef", (len(PEAK_POLY_TERMS),))):
            sub.array(key, shape)
        return x

    def mapping(self, name) -> dict:
        x = self.d.get(name, {})
        if not isinstance(x, dict):
            raise FormatError(f"expected a JSON object, got {type(x).__name__}", path=self.path, field=name)
        return x

    @staticmethod
    def curves_problems(curves: dict):
        for name, c in curves.items():
            if not isinstance(c, dict):
                yield name, f"expected an object of named lists, got {type(c).__name__}"
                continue
            for k, val in c.items():
                if isinstance(val, list):
                    try:
                        a = np.asarray(val, dtype=float)
                    except (TypeError, ValueError):
                        yield f"{name}.{k}", "expected (nested) lists of numbers"
                        continue
                    if not np.all(np.isfinite(a)):
                        yield f"{name}.{k}", "holds non-finite values"


def check_format_version(d: dict, path, version: int, v2_fields) -> None:
    """Refuse a card of another format version than ``version``, naming what an old card lacks.

    Format 1 has no column model or 3-D peak data (``v2_fields``); format 2 has the
    symmetric column model (one width per input); both must be re-characterized.  Format 3
    has the separable column model without the 3-D column table: it is still read (the
    emulator then uses the separable fit), and
    :func:`cimloc.device.characterize.add_column_table` makes it format 4, as it made the
    shipped cards.
    """
    fv = d.get("format_version")
    if not isinstance(fv, int) or not 1 <= fv <= version:
        raise FormatError(
            f"format version {fv!r} is not supported (this cimloc reads {version})", path=path, field="format_version"
        )
    if fv == 1:
        missing = next((f for f in v2_fields if f not in d), v2_fields[0])
        raise FormatError(
            f"missing: a format version {fv} card has no column model or 3-D peak data; "
            f"re-characterize it with 'cimloc characterize' (format version {version})",
            path=path,
            field=missing,
        )
    if fv == 3:  # the separable column model without the 3-D column table: read, the emulator falls back to it
        return
    if fv < version:
        raise FormatError(
            f"a format version {fv} card holds the symmetric column model (one width per input); "
            "format version 3 and later have one width per input and side of the peak: "
            "re-characterize it with 'cimloc characterize'",
            path=path,
            field="column_sigma_V",
        )
