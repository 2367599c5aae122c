"""cimloc: probabilistic localization on floating-gate compute-in-memory inverter arrays.

Layers, bottom first (docs/architecture.md gives the rule and the home of each concept):

- :mod:`cimloc.geometry`  SE(3) poses, quaternions (w, x, y, z), pinhole camera, eq. 5
- :mod:`cimloc.datasets`  readers/writers, the procedural default scene, depth rendering
- :mod:`cimloc.maps`      HMG function (eq. 10-11), HMGM and GMM learned by EM (eq. 12-13)
- :mod:`cimloc.device`    the 6T floating-gate inverter in ngspice, curve fits, device cards
- :mod:`cimloc.cim`       the emulated compute-in-memory array and its energy model
- :mod:`cimloc.localize`  the particle filter and its likelihood backends
- :mod:`cimloc.studies`   sweeps, metrics, figures and the report

Units are SI throughout (metres, seconds, volts, amperes, joules, watts); names carry
units where they would otherwise be ambiguous (``settle_ns``, ``power_uW``).
"""

from pathlib import Path

from cimloc.errors import CimlocError, InputError
from cimloc.kernel_cache import stamp_by_package
from cimloc.openmp import limit_spinning

stamp_by_package(Path(__file__).parent)  # a change anywhere in cimloc recompiles its cached kernels
limit_spinning()  # before any parallel kernel starts numba's OpenMP workers

__version__ = "0.1.0"

__all__ = ["CimlocError", "InputError", "__version__"]
