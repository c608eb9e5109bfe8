"""Where numba caches the compiled kernels: a directory per version of the kernel sources.

numba keys each cached kernel on its own source file only.  A kernel that calls a kernel of
another file (the pilot tick calls ``companion.formation.position_law.agent_law_kernel``; the
plant's attitude AIFTSMC and the position law call ``flightcore.sliding``) has the callee
compiled into it, so after an edit or an upgrade of the callee's file numba silently loads the
old machine code.  Seen here: the pilot's cached tick kept the previous position law after
``position.py`` changed.  So the cache lives in ``<base>/<hash of every .py file of
flightcore, companion and sim_bridge>`` (every package whose kernels can be inlined into
another's); any source change starts a fresh directory.  ``<base>`` is ``$NUMBA_CACHE_DIR``
if set, else the user cache directory (``$XDG_CACHE_HOME`` or ``~/.cache``)
``/companion-numba``.  Old directories can be deleted.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
_PACKAGES = ("flightcore", "companion", "sim_bridge")


def source_hash() -> str:
    """16 hex digits over the paths and bytes of every ``.py`` file of the three packages."""
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for f in sorted((_ROOT / pkg).rglob("*.py")):
            h.update(str(f.relative_to(_ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def base_dir() -> Path:
    """Return the root of the kernel caches: $NUMBA_CACHE_DIR, else <XDG cache>/companion-numba."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "companion-numba"


def configure() -> str:
    """Point numba's cache at this source version's directory and return that directory.

    Call it before any kernel is defined: numba reads the setting when it compiles.
    """
    import numba

    path = str(base_dir() / source_hash())
    numba.config.CACHE_DIR = path  # type: ignore[attr-defined]  # set at run time by numba
    return path
