"""Unit strings at the command-line and grid-file boundary, parsed with pint.

The data loader's column units and these strings share one registry
(:func:`evertcal.datasets.schema.registry`) and one rule for masses.

Values such as ``"10.34kPa"`` or ``"12.7 mm"`` become floats in SI units. A
quantity of the wrong kind (a length in kPa) is a clear error. Masses are
accepted where a force is asked for, as weights under standard gravity, since
tip loads are often given as hung masses ("15.8 g"). Likewise a mass per length
(``"7.5g/m"``) is accepted for a force per length (a tube's self-weight), as its
weight under standard gravity.
"""

from __future__ import annotations

import math

__all__ = ["KINDS", "parse"]

# kind -> (pint dimensionality, SI unit, an example)
KINDS = {
    "force": ("[force]", "N", "0.155N"),
    "length": ("[length]", "m", "0.357m"),
    "pressure": ("[pressure]", "Pa", "10.34kPa"),
    "force per length": ("[force] / [length]", "N/m", "0.07N/m"),
}
# kind -> the mass-based dimensionality read as a weight under standard gravity
_WEIGHT_OF = {"force": "[mass]", "force per length": "[mass] / [length]"}
# as the data loader says it (evertcal.datasets.schema)
_MIL_HINT = " (pint reads 'mil' as a milliradian; use 'thou')"


def _registry():
    from .schema import registry

    return registry()


def parse(text: str, kind: str, name: str) -> float:
    """Parse ``text`` as a quantity of ``kind`` and return it in SI units.

    Parameters
    ----------
    text : str
        A number with a unit, e.g. ``"0.155N"``, ``"15.8 g"``, ``"10.34kPa"``.
    kind : {"force", "length", "pressure", "force per length"}
        What the quantity must be. A mass is accepted for a force, and a mass per
        length for a force per length (weight under standard gravity).
    name : str
        The option name, for error messages.

    Raises
    ------
    ValueError
        If the text does not parse, has no unit, has a unit of another kind, or is not
        finite.
    """
    dim, si, example = KINDS[kind]
    ureg = _registry()
    cannot = f"{name}: cannot read {text!r} as a {kind} (try e.g. {example})"
    try:
        q = ureg.Quantity(text.strip())
    except Exception:
        # pint evaluates the text as an expression: besides its own errors that can be a
        # ZeroDivisionError ("1N/0"), a tokenize.TokenError ("(1"), an OverflowError
        # ("1N**1000") and more; every one of them is an unreadable quantity
        raise ValueError(cannot) from None
    if not isinstance(q, ureg.Quantity):
        raise ValueError(f"{name}: {text!r} has no unit; give one, e.g. {example}")
    try:
        angle = q.check("[]") and str(q.units) != "dimensionless"
        if q.dimensionless and not angle:
            raise ValueError(f"{name}: {text!r} has no unit; give one, e.g. {example}")
        if kind in _WEIGHT_OF and q.check(_WEIGHT_OF[kind]):
            q = q * ureg.standard_gravity
        if not q.check(dim):
            hint = _MIL_HINT if "mil" in {u for u, _ in q.unit_items()} else ""
            raise ValueError(
                f"{name}: {text!r} is not a {kind} (its unit is {q.units:~}){hint}; e.g. {example}"
            )
        value = float(q.to(si).magnitude)
    except ValueError:
        raise
    except Exception:
        raise ValueError(cannot) from None  # e.g. an OverflowError converting 2**2000
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {text!r}; e.g. {example}")
    return value
