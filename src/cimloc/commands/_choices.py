"""The library's choices and defaults that the ``map`` and ``localize`` parsers show, without importing it.

Building a parser must not import numba or SciPy (``cimloc --help`` answers at once), but
the names below live in modules that do (:mod:`cimloc.cim.modes`, :mod:`cimloc.localize.pipeline`,
:mod:`cimloc.localize.config`, :mod:`cimloc.localize.resampling`, :mod:`cimloc.datasets.layouts`).  So the parsers read
these copies, and ``tests/test_cli_help.py`` checks each one against the library: a change
there fails that test until it is made here too.
"""

from __future__ import annotations

#: :data:`cimloc.localize.pipeline.BACKENDS`, :data:`cimloc.cim.modes.CIM_MODES`, ``MODELS``.
BACKENDS = ("gmm", "hmgm", "cim")
CIM_MODES = ("paper", "banked")
MODELS = ("hmgm", "gmm")
#: :data:`cimloc.cim.modes.DEFAULT_COMPONENTS`, ``PAPER_SIGMA_M``, ``PAPER_ALPHA_M``, ``BANK_TILE_M``.
DEFAULT_COMPONENTS = 512
PAPER_SIGMA_M = 0.01
PAPER_ALPHA_M = 0.05
BANK_TILE_M = 0.5
#: The names of :data:`cimloc.datasets.layouts.FOLDER_LAYOUTS` (``--format``), in the order the help lists them.
FORMATS = ("rgbd-scenes", "tum", "open3d", "rosbag")
#: The keys of :data:`cimloc.localize.resampling.RESAMPLERS` and :data:`cimloc.localize.config.WEIGHTINGS`.
RESAMPLERS = ("multinomial", "residual", "stratified", "systematic")
WEIGHTINGS = ("bayesian", "eq15")
#: The defaults of :class:`cimloc.localize.config.FilterConfig` the ``localize`` flags set (dotted field names).
FILTER_DEFAULTS = {"pixels.per_frame": 256, "weighting.rule": "bayesian", "resampling.method": "systematic"}
