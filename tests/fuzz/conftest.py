"""Hypothesis profiles for the fuzz tests.

``ci`` (default): deterministic (derandomize) and bounded, the whole directory in well under
2 minutes on 2 shared cores.  ``long``: random seeds and many more examples, selected with
``HYPOTHESIS_PROFILE=long`` (see README.md); ``FUZZ_MAX_EXAMPLES=N`` sets its examples per test
(a long run that has to fit a time budget).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from hypothesis import HealthCheck, settings

sys.path.insert(0, str(Path(__file__).parent))

_SUPPRESS = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]

settings.register_profile("ci", derandomize=True, deadline=None, database=None,
                          max_examples=150, suppress_health_check=_SUPPRESS,
                          print_blob=True)
settings.register_profile("long", derandomize=False, deadline=None,
                          max_examples=int(os.environ.get("FUZZ_MAX_EXAMPLES", "20000")),
                          suppress_health_check=_SUPPRESS, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
