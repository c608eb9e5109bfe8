"""The tier table of tests/conftest.py names real test modules (a renamed slow module would
otherwise drop silently into the fast tier) and the markers reach the items."""

from __future__ import annotations

import importlib.util
from pathlib import Path

# by path: a bare `import conftest` finds whichever conftest.py is first on sys.path
_spec = importlib.util.spec_from_file_location("_tier_table", Path(__file__).with_name(
    "conftest.py"))
_tiers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_tiers)
HERE, SITL, SLOW = _tiers.HERE, _tiers.SITL, _tiers.SLOW


def test_that_every_tier_entry_exists():
    missing = [e for e in SLOW if not (HERE / e).exists()]
    assert not missing, missing


def test_that_every_sitl_entry_is_also_slow():
    assert set(SITL) <= set(SLOW)


def test_that_this_module_is_in_the_fast_tier(request):
    names = {m.name for m in request.node.iter_markers()}
    assert "slow" not in names and "sitl" not in names
