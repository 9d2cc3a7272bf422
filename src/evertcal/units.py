"""Unit strings at the command-line boundary, parsed with pint.

Values such as ``"10.34kPa"`` or ``"12.7 mm"`` become floats in SI units. A
quantity of the wrong kind (a length in kPa) is a clear error. Masses are
accepted where a force is asked for, as weights under standard gravity, since
tip loads are often given as hung masses ("15.8 g").
"""

from __future__ import annotations

from functools import cache

__all__ = ["KINDS", "parse"]

# kind -> (pint dimensionality, SI unit, an example)
KINDS = {
    "force": ("[force]", "N", "0.155N"),
    "length": ("[length]", "m", "0.357m"),
    "pressure": ("[pressure]", "Pa", "10.34kPa"),
}


@cache
def _registry():
    import pint

    return pint.UnitRegistry()


def parse(text: str, kind: str, name: str) -> float:
    """Parse ``text`` as a quantity of ``kind`` and return it in SI units.

    Parameters
    ----------
    text : str
        A number with a unit, e.g. ``"0.155N"``, ``"15.8 g"``, ``"10.34kPa"``.
    kind : {"force", "length", "pressure"}
        What the quantity must be. A mass is accepted for a force (weight under
        standard gravity).
    name : str
        The option name, for error messages.

    Raises
    ------
    ValueError
        If the text does not parse, has no unit, or has a unit of another kind.
    """
    import pint

    dim, si, example = KINDS[kind]
    ureg = _registry()
    try:
        q = ureg.Quantity(text.strip())
    except (pint.errors.PintError, ValueError, TypeError, AttributeError, SyntaxError):
        raise ValueError(f"{name}: cannot read {text!r} as a {kind} (try e.g. {example})") from None
    if not isinstance(q, ureg.Quantity) or q.dimensionless:
        raise ValueError(f"{name}: {text!r} has no unit; give one, e.g. {example}")
    if kind == "force" and q.check("[mass]"):
        q = q * ureg.standard_gravity
    if not q.check(dim):
        raise ValueError(
            f"{name}: {text!r} is not a {kind} (its unit is {q.units:~}); e.g. {example}"
        )
    return float(q.to(si).magnitude)
