"""``evertcal predict`` and ``evertcal allowable``: a calibration run applied to new conditions.

``predict`` gives the probability that a new specimen collapses and the typical
tip deflection, each with a 90 % interval over the posterior draws;
``allowable`` gives the largest load or length, or the smallest pressure, at
which that probability equals alpha. Values on the command line carry units
(``--load 15.8g``); ``--json`` prints SI values as ``{"mean", "q05", "q95",
"unit"}`` objects, with infinities as null and a ``note`` saying why.
"""

from __future__ import annotations

import json
import math
import sys

from ..jsonout import dumps
from .args import Choices, add_beam_args, add_choice, add_group_args, add_json, add_max_draws

__all__ = ["register"]

# display unit per SI unit: (factor, label)
_SHOW = {"load": (1.0, "N"), "length": (1e3, "mm"), "pressure": (1e-3, "kPa")}
_SHOW.update(radius=(1e3, "mm"), thickness=(1e3, "mm"), tip_deflection=(1e3, "mm"))
# the conditions of a prediction (evertcal.calib.predict.CONDITIONS, without importing it)
CONDITIONS = ("load", "length", "pressure", "radius", "thickness")
_SI = {"load": "N", "length": "m", "pressure": "Pa", "radius": "m", "thickness": "m"}


def register(sub) -> None:
    """Add the ``predict`` and ``allowable`` subparsers to ``sub``."""
    p = sub.add_parser(
        "predict", help="collapse probability and tip deflection with 90 %% intervals, from a run"
    )
    add_group_args(p)
    add_beam_args(p, CONDITIONS)
    _common_args(p)
    p.set_defaults(func=_cmd_predict)

    p = sub.add_parser(
        "allowable", help="the load, length or pressure at which P(collapse) = alpha, from a run"
    )
    add_group_args(p)
    add_choice(
        p,
        "--solve-for",
        choices=Choices(".calib.predict", "SOLVE_FOR"),
        metavar="QUANTITY",
        required=True,
        help="largest load, largest length or smallest pressure",
    )
    p.add_argument(
        "--alpha", type=float, default=0.05, help="accepted P(collapse), in (0, 1); default 0.05"
    )
    add_beam_args(p, CONDITIONS, required={"radius", "thickness"})
    _common_args(p)
    p.set_defaults(func=_cmd_allowable)


def _common_args(p) -> None:
    add_max_draws(p, help="use at most this many posterior draws")
    add_json(p)


def _number(v: float):
    return float(v) if math.isfinite(v) else None


def _stat(values, unit: str, why_inf: str) -> dict:
    """{"mean", "q05", "q95", "unit"} in SI, with null (and a note) for an infinite value."""
    mean, q05, q95 = (float(v) for v in values)
    out = {"mean": _number(mean), "q05": _number(q05), "q95": _number(q95), "unit": unit}
    if not all(math.isfinite(v) for v in (mean, q05, q95)):
        out["note"] = f"null stands for +inf (JSON has none): {why_inf}"
    return out


def _show(name: str, value: float) -> str:
    k, unit = _SHOW[name]
    if math.isinf(value):
        return f"inf {unit}"
    return f"{value * k:.4g} {unit}"


def _conditions(values: dict) -> dict:
    return {k: {"value": float(v), "unit": _SI[k]} for k, v in values.items()}


def _header(args, collapse_law: str, draws: int, given: dict) -> None:
    print(
        f"{args.material}/{args.construction}, collapse law {collapse_law}, {draws} posterior draws"
    )
    print("conditions: " + ", ".join(f"{k} {_show(k, v)}" for k, v in given.items()))


def _draws(ds) -> int:
    draws = ds.attrs["draws"]
    return int(draws) if not isinstance(draws, str) else int(next(iter(json.loads(draws).values())))


def _warn(warnings: list[str]) -> None:
    for w in warnings:
        print(f"WARNING: {w}", file=sys.stderr)


def _extrapolation_warnings(row) -> list[str]:
    if not bool(row["extrapolation"]):
        return []
    return [
        f"extrapolation: {row['extrapolation_reason'].item()}; the calibration does not "
        "cover this condition, so the numbers rest on the model's form alone"
    ]


def _cmd_predict(args) -> int:
    from ..calib import fit
    from ..calib import predict as pr

    given = {k: getattr(args, k) for k in pr.CONDITIONS}
    tree = fit.load_run(args.run)
    ds = pr.predict(
        tree,
        {"material": args.material, "construction": args.construction, **given},
        max_draws=args.max_draws,
    )
    row = ds.isel(condition=0)
    # a run without collapse observations gives deflections only, and says so
    prob = row["collapse_probability"].values if "collapse_probability" in row else None
    defl = row["tip_deflection"].values
    warnings = _extrapolation_warnings(row)
    if args.json:
        doc = {
            "collapse_probability": (
                _stat(prob, "1", "cannot happen")
                if prob is not None
                else {"value": None, "note": pr.NO_COLLAPSE}
            ),
            "tip_deflection": _stat(
                defl,
                "m",
                "the typical tube reaches its hinge (root collapse, xi_L >= pi) in the "
                "draws concerned",
            ),
            "extrapolation": bool(row["extrapolation"]),
            "warnings": warnings,
            "material": args.material,
            "construction": args.construction,
            "conditions": _conditions(given),
            "collapse_law": str(row["collapse_law"].item()),
            "draws": _draws(ds),
        }
        print(dumps(doc))
        _warn(warnings)
        return 0
    _header(args, str(row["collapse_law"].item()), _draws(ds), given)
    print()
    print(f"{'':24} {'mean':>11} {'5 %':>11} {'95 %':>11}")
    if prob is None:
        print(f"{'collapse probability':24} {pr.NO_COLLAPSE}")
    else:
        print(f"{'collapse probability':24} " + " ".join(f"{v:11.4g}" for v in prob))
    cells = ("inf (hinge)" if math.isinf(v) else f"{v * 1e3:.4g}" for v in defl)
    print(f"{'tip deflection [mm]':24} " + " ".join(f"{c:>11}" for c in cells))
    print("\nmean: posterior predictive; 5 %, 95 %: the 90 % interval over the posterior draws")
    _warn(warnings)
    return 0


def _cmd_allowable(args) -> int:
    from ..calib import fit
    from ..calib import predict as pr

    q = args.solve_for
    given = {k: getattr(args, k) for k in pr.CONDITIONS if k != q and getattr(args, k) is not None}
    tree = fit.load_run(args.run)
    ds = pr.allowable(
        tree,
        args.material,
        args.construction,
        q,
        alpha=args.alpha,
        load=args.load,
        length=args.length,
        pressure=args.pressure,
        radius=args.radius,
        thickness=args.thickness,
        max_draws=args.max_draws,
    )
    row = ds.isel(condition=0)
    value = row[q].values
    warnings = _extrapolation_warnings(row)
    why = (
        f"no finite {q} brings P(collapse) down to alpha: the collapse threshold lies "
        "below the unwrinkled deflection"
    )
    if args.json:
        doc = {
            q: _stat(value, _SI[q], why),
            "alpha": ds.attrs["alpha"],
            "solve_for": q,
            "extrapolation": bool(row["extrapolation"]),
            "warnings": warnings,
            "material": args.material,
            "construction": args.construction,
            "conditions": _conditions(given),
            "collapse_law": ds.attrs["collapse_law"],
            "draws": _draws(ds),
        }
        print(dumps(doc))
        _warn(warnings)
        return 0
    _header(args, ds.attrs["collapse_law"], _draws(ds), given)
    word = "smallest" if q == "pressure" else "largest"
    print(f"\n{word} {q} at P(collapse) = {args.alpha:g}:  {_show(q, float(value[0]))}")
    print(
        f"90 % band of the per-draw {q}s:  {_show(q, float(value[1]))} to "
        f"{_show(q, float(value[2]))}"
    )
    if not math.isfinite(float(value[0])):
        print(f"({why})")
    _warn(warnings)
    return 0
