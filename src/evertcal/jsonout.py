"""The one JSON writer of evertcal: strict JSON, with null and a note for non-finite numbers.

JSON has no infinity and no NaN. Python's :mod:`json` writes them as the bare
tokens ``Infinity`` and ``NaN`` by default, which strict parsers (``jq``,
JavaScript's ``JSON.parse``) refuse. Everything evertcal prints or saves as JSON
goes through :func:`dumps` (or :func:`write`), which applies one rule: a
non-finite number becomes ``null``, and the object that holds it gets a
``"note"`` saying what each null stands for (an object's own ``"note"`` is kept:
the caller has said why already). Numbers inside a list are nulled the same way,
and the note goes to the object holding the list.

>>> print(dumps({"load": {"value": float("inf"), "unit": "N"}}, indent=None))
{"load": {"value": null, "unit": "N", "note": "null stands for inf (JSON has none): value"}}
"""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["dumps", "strict", "write"]


def _word(x: float) -> str:
    if math.isnan(x):
        return "NaN"
    return "inf" if x > 0 else "-inf"


def _is_bad(x) -> bool:
    return isinstance(x, float) and not math.isfinite(x)


def _plain(value):
    """Turn numpy scalars and arrays into Python numbers and lists (anything else as is)."""
    item = getattr(value, "tolist", None)
    if item is not None and type(value).__module__ == "numpy":
        return value.tolist()
    return value


def _strict_list(values: list, found: set) -> list:
    out = []
    for v in values:
        v = _plain(v)
        if _is_bad(v):
            found.add(_word(v))
            out.append(None)
        elif isinstance(v, list | tuple):
            out.append(_strict_list(list(v), found))
        else:
            out.append(strict(v))
    return out


def strict(obj):
    """A copy of ``obj`` with every non-finite float replaced by None, and notes added.

    A top-level non-finite number (not inside an object) becomes None without a note.
    """
    obj = _plain(obj)
    if _is_bad(obj):
        return None
    if isinstance(obj, list | tuple):
        return _strict_list(list(obj), set())
    if not isinstance(obj, dict):
        return obj
    out, notes = {}, []
    for key, v in obj.items():
        v = _plain(v)
        if _is_bad(v):
            out[key] = None
            notes.append(f"{key} is {_word(v)}")
        elif isinstance(v, list | tuple):
            found: set = set()
            out[key] = _strict_list(list(v), found)
            if found:
                notes.append(f"nulls in {key} are {' or '.join(sorted(found))}")
        else:
            out[key] = strict(v)
    if notes and "note" not in out:
        out["note"] = _note(notes)
    return out


def _note(notes: list[str]) -> str:
    # one non-finite entry: "null stands for inf (JSON has none): value"
    if len(notes) == 1 and " is " in notes[0]:
        key, word = notes[0].split(" is ", 1)
        return f"null stands for {word} (JSON has none): {key}"
    return "JSON has no inf or NaN, so null stands for them: " + "; ".join(notes)


def dumps(obj, *, indent: int | None = 1, **kwargs) -> str:
    """``obj`` as strict JSON text (see the module docstring); never writes Infinity or NaN."""
    import json

    return json.dumps(strict(obj), indent=indent, allow_nan=False, **kwargs)


def write(obj, path, *, indent: int | None = 1) -> Path:
    """Write ``obj`` as strict JSON to ``path`` atomically (see :mod:`evertcal.atomic`)."""
    from .atomic import atomic_path

    text = dumps(obj, indent=indent) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
