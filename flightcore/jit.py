"""The decorator of the compiled kernels that run every tick: numba without reference counting.

With numba's runtime (NRT) on, each array view a kernel takes (``states[i]``, ``rows[i, 0:3]``)
and many array arguments cost two atomic reference-count updates.  In `companion sim`'s loop
those updates were a fifth of the wall time (issue 9; ``perf``: the two ``lock`` instructions
of NRT_incref / NRT_decref), spread over a hundred call sites.  A kernel compiled with
`kernel` has NRT off: it works on arrays its caller owns and keeps alive for the call, takes
views of them for free, and can neither allocate (``np.empty`` does not compile in it, which
keeps the rule enforced) nor return an array.  Its callees are compiled the same way.  The
floats are those of the same code with NRT on: the pinned digests of
tests/companion/test_sim_digest.py held when the loop's kernels moved to it.

``_nrt`` is numba's own (underscored) compile option: numba compiles its own sort and string
kernels with it and tests it.  If a numba release drops it, every `kernel` fails to compile
at once, with numba's error naming it.
"""

from __future__ import annotations

from functools import partial
from typing import Any

from numba import njit

#: ``@kernel`` or ``@kernel(fastmath=..., inline=...)``: ``njit(cache=True)`` with NRT off.
kernel: Any = partial(njit, cache=True, _nrt=False)   # Any: numba is untyped here

__all__ = ["kernel"]
