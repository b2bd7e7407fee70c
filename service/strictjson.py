"""Strict, bounded JSON decoding of request payloads that come from the network.

The payload is size-limited, must be UTF-8, must be strict JSON (no ``NaN``/``Infinity``, no
numbers that overflow to inf, no duplicate keys), and its nesting depth is checked before the
JSON parser runs (a linear scan: hostile nesting never reaches the recursive parser).  Every
rejection is an :class:`~ffplan.planner.errors.InvalidRequestError` naming ``payload``.
"""
from __future__ import annotations

import json
import math
import re
from typing import Any

from ffplan.planner.errors import InvalidRequestError

MAX_REQUEST_BYTES = 256 * 1024      # [bytes] a request payload larger than this is rejected
MAX_DEPTH = 32                      # maximum nesting of JSON arrays / objects in a request

# a JSON string literal (escapes included); used to blank strings out before counting brackets
_STRING_RE = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)   # unrolled: linear and fast on long strings
_BRACKET_RE = re.compile(r"[\[\]{}]")


def _reject_constant(name: str):
    raise InvalidRequestError(f"{name} is not JSON", field="payload", value=name,
                              allowed="finite numbers only (strict JSON: no NaN / Infinity)")


def _strict_float(text: str) -> float:
    f = float(text)
    if not math.isfinite(f):
        raise InvalidRequestError("number overflows to infinity", field="payload",
                                  value=text[:40], allowed="finite numbers (|x| < 1.8e308)")
    return f


def _no_duplicates(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise InvalidRequestError(f"duplicate key {k!r} in a JSON object", field="payload",
                                      value=k, allowed="each key once")
        d[k] = v
    return d


def check_depth(text: str, limit: int = MAX_DEPTH) -> int:
    """Nesting depth of arrays / objects in JSON ``text``, without parsing it.

    String literals are blanked out first, so brackets inside strings do not
    count.  Raises :class:`InvalidRequestError` as soon as the depth exceeds
    ``limit`` (linear time; never recurses).
    """
    stripped = _STRING_RE.sub('""', text)
    depth = deepest = 0
    for m in _BRACKET_RE.finditer(stripped):
        if m.group() in "[{":
            depth += 1
            if depth > limit:
                raise InvalidRequestError(f"JSON nested deeper than {limit} levels", field="payload",
                                          value=f"depth > {limit}", allowed=f"at most {limit} levels")
            deepest = max(deepest, depth)
        else:
            depth -= 1
    return deepest


def decode_json(data: bytes | bytearray | str | None, *, max_bytes: int = MAX_REQUEST_BYTES,
                max_depth: int = MAX_DEPTH) -> Any:
    """Strict, bounded JSON decoding of a request payload.

    Raises :class:`InvalidRequestError` (field ``payload``) for: no payload,
    more than ``max_bytes`` bytes, not UTF-8, nesting deeper than
    ``max_depth``, not JSON, ``NaN``/``Infinity``, numbers overflowing to
    inf, integers too long to convert, duplicate keys.
    """
    if data is None:
        raise InvalidRequestError("the request has no payload", field="payload",
                                  allowed='a JSON object {"problem": ...}')
    n = len(data.encode("utf-8")) if isinstance(data, str) else len(data)
    if n > max_bytes:
        raise InvalidRequestError(f"request payload of {n} bytes is too large", field="payload",
                                  value=n, allowed=f"at most {max_bytes} bytes")
    if n == 0:
        raise InvalidRequestError("the request payload is empty", field="payload",
                                  allowed='a JSON object {"problem": ...}')
    if isinstance(data, str):
        text = data
    else:
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidRequestError(f"request payload is not UTF-8: {exc.reason} at byte {exc.start}",
                                      field="payload", allowed="UTF-8 JSON") from None
    check_depth(text, max_depth)
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_strict_float,
                          object_pairs_hook=_no_duplicates)
    except InvalidRequestError:
        raise
    except json.JSONDecodeError as exc:
        raise InvalidRequestError(f"request payload is not JSON: {exc.msg} at line {exc.lineno} "
                                  f"column {exc.colno}", field="payload", allowed="a JSON object") from None
    except (ValueError, RecursionError) as exc:   # e.g. an integer with more than 4300 digits
        raise InvalidRequestError(f"request payload cannot be decoded: {exc}", field="payload",
                                  allowed="a JSON object") from None
