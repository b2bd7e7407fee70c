"""ffplan.service.strictjson: strict, bounded JSON decoding of network payloads."""
from __future__ import annotations

import json

import pytest

from ffplan.planner import errors
from ffplan.service import strictjson as S


def test_decode_accepts_plain_json():
    d = S.decode_json(b'{"a": [1, 2.5, "x", null, true], "b": {"c": -3e5}}')
    assert d == {"a": [1, 2.5, "x", None, True], "b": {"c": -3e5}}


@pytest.mark.parametrize("text", [b'{"x": NaN}', b'{"x": Infinity}', b'{"x": -Infinity}', b'[1e400]',
                                  b'{"x": -1e309}'])
def test_decode_rejects_non_finite(text):
    with pytest.raises(errors.InvalidRequestError) as ei:
        S.decode_json(text)
    assert ei.value.field == "payload"


def test_decode_rejects_duplicates_bad_utf8_empty_none_and_huge_ints():
    for bad in (b'{"a": 1, "a": 2}', b"\xff\xfe{}", b"", None, b'{"s": ' + b"7" * 5000 + b"}"):
        with pytest.raises(errors.InvalidRequestError):
            S.decode_json(bad)


def test_size_limit_is_exact():
    body = b'{"p": "' + b"x" * 100 + b'"}'
    assert S.decode_json(body, max_bytes=len(body)) == {"p": "x" * 100}
    with pytest.raises(errors.InvalidRequestError) as ei:
        S.decode_json(body, max_bytes=len(body) - 1)
    assert ei.value.value == len(body)


def test_depth_limit_counts_brackets_outside_strings_only():
    limit = 8
    ok = "[" * limit + "]" * limit
    assert S.check_depth(ok, limit) == limit
    assert S.decode_json(ok, max_depth=limit) is not None
    too_deep = "[" * (limit + 1) + "]" * (limit + 1)
    with pytest.raises(errors.InvalidRequestError):
        S.decode_json(too_deep, max_depth=limit)
    # brackets inside strings (also after escaped quotes) are not nesting
    s = json.dumps({"s": "[[[[{{{{\\\"[[[[" * 10})
    assert S.check_depth(s, limit) == 1
    assert S.decode_json(s, max_depth=limit)["s"].startswith("[[[[")


def test_hostile_nesting_at_the_size_limit_is_rejected_without_recursion():
    deep = b"[" * S.MAX_REQUEST_BYTES
    with pytest.raises(errors.InvalidRequestError) as ei:
        S.decode_json(deep)
    assert "deeper" in str(ei.value)
    # a long flat string right at the limit is fine (the string-blanking regex is linear)
    flat = b'{"s": "' + b"a" * (S.MAX_REQUEST_BYTES - 20) + b'"}'
    assert len(S.decode_json(flat)["s"]) == S.MAX_REQUEST_BYTES - 20
