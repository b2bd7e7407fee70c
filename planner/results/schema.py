"""The JSON Schema of the plan JSON (``ffplan/plan@1``) and the error object.

The schema is ``docs/schema/plan.schema.json`` (JSON Schema draft 2020-12; the
package carries it as ``plan.schema.json`` beside this module); the fields and
their units are described in ``docs/plan-format.md``.  The schema checks what
one field can say on its own (types, enums, widths of ``base`` / ``ee`` rows by
the robot's root, the eight metric keys, the error object); what needs two
fields (``len(q) == len(t)``, rows of ``len(joint_names)``) is checked by
:meth:`ffplan.planner.results.plan.Plan.from_dict` and by the replay.

Used by ``ffplan verify`` before a plan is replayed, and by the tests on every
plan the planner, the baselines and the service write.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import jsonschema

from ffplan.planner.errors import InvalidRequestError, PlanFileError

SCHEMA_FILE = Path(__file__).with_name("plan.schema.json")
DEFINITIONS = ("error", "error_reply")     # sub-schemas under $defs that can be checked on their own


@functools.lru_cache(maxsize=1)
def load_schema() -> dict:
    """The plan schema as a dict (read once per process)."""
    return json.loads(SCHEMA_FILE.read_text())


@functools.lru_cache(maxsize=None)
def validator(definition: str | None = None) -> jsonschema.Draft202012Validator:
    """A validator of a plan (``definition=None``) or of one of :data:`DEFINITIONS`."""
    schema = load_schema()
    if definition is not None:
        if definition not in DEFINITIONS:
            raise InvalidRequestError("unknown schema definition", field="definition", value=definition,
                                      allowed=", ".join(DEFINITIONS))
        schema = {"$ref": f"#/$defs/{definition}", "$defs": schema["$defs"]}
    return jsonschema.Draft202012Validator(schema)


def field_path(path) -> str:
    """A JSON location as one field name: ``metrics.fuel``, ``q[3][1]``, ``error.code``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def error_field(err: jsonschema.ValidationError) -> str:
    """The field a violation is about; for a missing key, the key itself (``metrics.fuel``)."""
    path = list(err.absolute_path)
    if err.validator == "required" and isinstance(err.instance, dict):
        missing = [k for k in err.validator_value if k not in err.instance]
        path += missing[:1]
    return field_path(path) or "(top level)"


def _line(err: jsonschema.ValidationError) -> str:
    where = error_field(err)
    return f"{where}: {err.message if len(err.message) < 200 else err.message[:197] + '...'}"


def schema_errors(obj: Any, definition: str | None = None) -> list[str]:
    """The violations of the schema, one line per field (``field: what is wrong``); ``[]`` when valid.

    Args:
        obj: a decoded plan JSON (or an error object / error reply, see ``definition``).
        definition: ``None`` for a plan, else one of :data:`DEFINITIONS`.
    """
    by_field: dict[str, list] = {}
    for e in validator(definition).iter_errors(obj):
        by_field.setdefault(error_field(e), []).append(e)
    return [_line(jsonschema.exceptions.best_match(by_field[f])) for f in sorted(by_field)]


def check_plan_json(obj: Any) -> None:
    """Raise :class:`PlanFileError` naming the field when ``obj`` is not a valid ``ffplan/plan@1`` plan.

    The message is one line: the most relevant violation (``jsonschema.exceptions.best_match``)
    and how many there are in all.
    """
    errs = list(validator().iter_errors(obj))
    if not errs:
        return
    best = jsonschema.exceptions.best_match(errs)
    msg = best.message if len(best.message) < 200 else best.message[:197] + "..."
    more = f" ({len(errs) - 1} more violations)" if len(errs) > 1 else ""
    raise PlanFileError(f"plan does not match the schema ffplan/plan@1: {msg}{more}", field=error_field(best),
                        allowed="see docs/plan-format.md")
