"""cfsgen: coupling field simulation of soft capacitive sensor arrays on soft robots.

Importing the package sets two things of the process environment that the
numerical libraries read once, when they start, unless the user set them:

* idle OpenMP and OpenBLAS threads sleep instead of spinning
  (:data:`cfsgen.threads.WAIT_DEFAULTS`);
* numba's on-disk cache of compiled kernels goes to ``<cache>/numba``
  (``$CFSGEN_CACHE`` or ``~/.cache/cfsgen``) when the installed package's
  folder is not writable, so a first run's compilation is kept.
"""

import os as _os
import sys as _sys


def _environment() -> None:
    from cfsgen.threads import WAIT_DEFAULTS

    for k, v in WAIT_DEFAULTS.items():
        _os.environ.setdefault(k, v)
    if "NUMBA_CACHE_DIR" in _os.environ or _os.access(_os.path.dirname(__file__), _os.W_OK):
        return
    from cfsgen.io import cache_dir

    _os.environ["NUMBA_CACHE_DIR"] = str(cache_dir() / "numba")
    if "numba" in _sys.modules:  # imported before cfsgen: its config has read the environment already
        _sys.modules["numba"].config.CACHE_DIR = _os.environ["NUMBA_CACHE_DIR"]


_environment()
