"""cimloc.plotting.pyplot: Matplotlib on the non-interactive Agg backend, whatever the environment asks."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def test_pyplot_is_agg_even_when_the_environment_names_an_interactive_backend(tmp_path):
    code = (
        "import json, sys\n"
        "from cimloc.plotting import pyplot\n"
        "plt = pyplot()\n"
        "fig, ax = plt.subplots()\n"
        "ax.plot([0, 1], [1, 0])\n"
        "fig.savefig(sys.argv[1])\n"
        "print(json.dumps([plt.get_backend().lower(), 'matplotlib.pyplot' in sys.modules]))\n"
    )
    out = tmp_path / "f.png"
    env = dict(os.environ, MPLBACKEND="TkAgg")
    r = subprocess.run([sys.executable, "-c", code, str(out)], env=env, capture_output=True, text=True, check=True)
    assert json.loads(r.stdout.strip().splitlines()[-1]) == ["agg", True]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_importing_the_module_does_not_import_matplotlib():
    code = "import sys, cimloc.plotting\nprint('matplotlib' in sys.modules)\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
