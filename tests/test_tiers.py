"""The tier table of tests/conftest.py names real test modules (a renamed slow module would
otherwise drop silently into the fast tier) and the markers reach the items."""

from __future__ import annotations

from conftest import HERE, SITL, SLOW


def test_that_every_tier_entry_exists():
    missing = [e for e in SLOW if not (HERE / e).exists()]
    assert not missing, missing


def test_that_every_sitl_entry_is_also_slow():
    assert set(SITL) <= set(SLOW)


def test_that_this_module_is_in_the_fast_tier(request):
    names = {m.name for m in request.node.iter_markers()}
    assert "slow" not in names and "sitl" not in names
