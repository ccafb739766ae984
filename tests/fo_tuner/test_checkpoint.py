"""fo_tuner.checkpoint: the one JSON encoding of results, checkpoints and optimiser states."""
import json
import math

import numpy as np
import pytest

from fo_tuner import checkpoint as ck
from fo_tuner.optimizers import dumps_state, loads_state


def _doc():
    return {"a": np.array([[1.0, np.inf], [-np.inf, np.nan]]), "b": np.int64(3),
            "c": (np.float32(0.1), float("inf")), "d": {"e": np.arange(3)}, 1: "key"}


def test_typed_arrays_round_trip_exactly_through_strict_json():
    x = np.random.default_rng(0).standard_normal((4, 5)) * 1e300
    doc = dict(_doc(), x=x)
    text = json.dumps(ck.to_jsonable(doc, typed_arrays=True), allow_nan=False)
    back = ck.from_jsonable(json.loads(text), typed_arrays=True)
    assert back["x"].dtype == x.dtype and np.array_equal(back["x"], x)          # bit for bit
    a = back["a"]
    assert a.shape == (2, 2) and a[0, 1] == np.inf and a[1, 0] == -np.inf and math.isnan(a[1, 1])
    assert back["b"] == 3 and back["c"][1] == math.inf and back["1"] == "key"
    assert back["d"]["e"].dtype == np.arange(3).dtype


def test_plain_mode_gives_lists_and_keeps_typed_arrays_as_written():
    enc = ck.to_jsonable(_doc())
    assert enc["a"] == [[1.0, {"__float__": "inf"}], [{"__float__": "-inf"}, {"__float__": "nan"}]]
    json.dumps(enc, allow_nan=False)                                  # strict JSON
    back = ck.from_jsonable(enc)
    assert back["a"][0][1] == math.inf and back["d"]["e"] == [0, 1, 2]
    typed = {"s": ck.to_jsonable(np.ones(2), typed_arrays=True)}
    assert ck.to_jsonable(typed) == typed and ck.from_jsonable(typed) == typed   # passed through


def test_atomic_write_leaves_no_temporary_files(tmp_path):
    p = tmp_path / "sub" / "f.json"
    for durable in (False, True):
        ck.atomic_write_json(p, _doc(), durable=durable)
        assert ck.read_json(p)["b"] == 3
    assert sorted(x.name for x in p.parent.iterdir()) == ["f.json"]
    with pytest.raises(TypeError):
        ck.atomic_write_json(p, {"bad": object()})
    assert sorted(x.name for x in p.parent.iterdir()) == ["f.json"]   # old file kept, tmp removed
    assert ck.read_json(p)["b"] == 3


def test_optimizer_state_text_is_the_typed_encoding():
    st = {"x": np.array([0.5, np.nan])}
    enc = ck.to_jsonable(st, typed_arrays=True)
    assert loads_state(dumps_state(enc)) == json.loads(json.dumps(enc))
    assert enc["x"]["__ndarray__"][1] == "nan"


def test_run_key_depends_on_what_changes_a_run():
    s = {"population": 30, "seed": 0}
    k = ck.run_key(s, "PID", 0)
    assert k == ck.run_key(dict(s), "PID", 0) and len(k) == 20
    assert len({k, ck.run_key(s, "PID", 1), ck.run_key(s, "FOPID", 0),
                ck.run_key(dict(s, seed=1), "PID", 0)}) == 4
