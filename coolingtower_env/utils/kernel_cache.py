"""Numba's on-disk cache of the package's compiled kernels, kept in step with every kernel source.

Numba keys a cached kernel on the file that defines it (its modification time and size), and on nothing it
calls. The kernels of ``faults.py`` and ``surrogates/surrogate_env.py`` inline ``physics.py``'s functions, so
after an edit of ``physics.py`` alone a checkout with a warm cache ran them with the old physics (it happened:
BENCHMARKS.md, issue 38's third round). So importing ``coolingtower_env`` points numba's cache
(``NUMBA_CACHE_DIR``) at a directory named after a hash of all :data:`KERNEL_SOURCES`: an edit of any of them
starts a new cache, and every kernel compiles once more. The directory sits next to the sources, as numba's own
default does; where that is not writable numba falls back to its other places. A ``NUMBA_CACHE_DIR`` the user
set wins (and the hazard above is then the user's). Old directories are not removed: ``__pycache__`` can go.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from collections.abc import Iterable
from pathlib import Path

__all__ = ["KERNEL_SOURCES", "configure_kernel_cache", "kernel_cache_dir"]

ROOT = Path(__file__).resolve().parents[2]
"""The directory that holds the ``coolingtower_env`` and ``surrogates`` packages."""
KERNEL_SOURCES = ("coolingtower_env/tower/physics.py", "coolingtower_env/tower/psychrometrics.py",
                  "coolingtower_env/plant/faults.py", "surrogates/surrogate_env.py", "surrogates/lstm_bptt.py")
"""Every file that defines a cached numba kernel, relative to :data:`ROOT`."""
_OURS = re.compile(r"numba-[0-9a-f]{16}$")


def kernel_cache_dir(sources: Iterable[Path]) -> Path:
    """``__pycache__/numba-<hash>`` beside the first of ``sources``' packages: the hash of their contents."""
    sources = [Path(path) for path in sources]
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return sources[0].parents[1] / "__pycache__" / f"numba-{digest.hexdigest()[:16]}"


def configure_kernel_cache() -> None:
    """Point numba's cache at :func:`kernel_cache_dir` of :data:`KERNEL_SOURCES`, unless the user chose one
    (a value of ours, inherited by a worker process, is replaced); also when numba is already imported."""
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen and not _OURS.search(chosen):
        return
    sources = [ROOT / source for source in KERNEL_SOURCES if (ROOT / source).is_file()]
    if not sources:
        return
    directory = str(kernel_cache_dir(sources))
    os.environ["NUMBA_CACHE_DIR"] = directory
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = directory
