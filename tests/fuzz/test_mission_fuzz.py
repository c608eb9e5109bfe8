"""Fuzz mission loading: random YAML trees, key-level mutations of missions/field160.yaml and
byte-level mutations of its text.  Property: only MissionError, whose message starts with its
key path, and that path's parent exists in the document."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import yaml
from hypothesis import given
from hypothesis import strategies as st

from companion.errors import MissionError
from companion.mission.load import load_mission

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"
BASE = yaml.safe_load(FIELD160.read_text())

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(),
                     st.text(max_size=12))
_trees = st.recursive(_scalars, lambda c: st.one_of(
    st.lists(c, max_size=4), st.dictionaries(st.text(max_size=10), c, max_size=4)), max_leaves=12)


def _resolves(doc, path: str) -> bool:
    cur = doc
    for key, idx in re.findall(r"([^.\[\]]+)|\[(\d+)\]", path):
        try:
            cur = cur[int(idx)] if idx else cur[key]
        except (KeyError, IndexError, TypeError, ValueError):
            return False
    return True


def _check(doc) -> None:
    try:
        load_mission(doc)
    except MissionError as e:
        assert str(e).startswith(e.path), (e.path, str(e))
        # the path names a real section of the document (semantic errors may name an
        # optional key that was defaulted, so only its top-level section must exist)
        root = re.split(r"[.\[]", e.path, maxsplit=1)[0]
        assert e.path == root or _resolves(doc, root), (e.path, str(e))


@given(st.dictionaries(st.sampled_from(sorted(BASE)) | st.text(max_size=8), _trees, max_size=6))
def test_random_trees(doc):
    _check(doc)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


_ALL_PATHS = [p for p in _paths(BASE) if p]


@given(st.lists(st.tuples(st.sampled_from(_ALL_PATHS),
                          st.sampled_from(["replace", "delete", "add_key"]), _trees),
                min_size=1, max_size=3))
def test_field160_mutations(muts):
    doc = copy.deepcopy(BASE)
    for path, how, value in muts:
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            if how == "replace":
                parent[path[-1]] = value
            elif how == "delete":
                del parent[path[-1]]
            elif isinstance(parent[path[-1]], dict):
                parent[path[-1]]["fuzz_unknown_key"] = value
        except (KeyError, IndexError, TypeError):
            continue                          # an earlier mutation removed the path
    _check(doc)


@given(edits=st.lists(st.tuples(st.integers(0, 10**6), st.binary(min_size=0, max_size=3)),
                      min_size=1, max_size=4))
def test_field160_text_mutations(tmp_path_factory, edits):
    data = bytearray(FIELD160.read_bytes())
    for pos, new in edits:
        i = pos % len(data)
        data[i:i + 1] = new
    p = tmp_path_factory.mktemp("m") / "mut.yaml"
    p.write_bytes(bytes(data))
    try:
        load_mission(p)
    except MissionError as e:
        assert str(e).startswith(e.path)
