"""``evertcal contact``: the force on an obstacle and the tube's shape from a tip displacement.

A calibration run, the displacement the obstacle imposes on the tip, and the
tube's length, pressure, radius and thickness give the tip load (the force on
the obstacle), the probability that the tube has buckled, the tip slope and
pose, and the deflection profile at the seed's marker positions, each with its
90 % band over the posterior (:func:`evertcal.calib.contact.contact`).
"""

from __future__ import annotations

import math

from ..jsonout import dumps
from .args import add_beam_args, add_json, add_max_draws, add_seed, quantity

__all__ = ["register"]

DEG = 180.0 / math.pi


def register(sub) -> None:
    """Add the ``contact`` subparser to the sub-parser action ``sub``."""
    p = sub.add_parser(
        "contact",
        help="force on an obstacle, buckling, tip pose and profile from a tip displacement",
        description="The force on an obstacle and the tube's shape from a tip displacement, "
        "with 90 % bands from a calibration run. Values carry units (21mm); JSON is in SI.",
    )
    p.add_argument("run", help="calibration run file (from evertcal calibrate)")
    p.add_argument(
        "--displacement",
        type=quantity("length", "--displacement"),
        required=True,
        help="tip displacement imposed by the obstacle, e.g. 21mm",
    )
    add_beam_args(p, ("length", "pressure"))
    p.add_argument("--material", required=True, help="a material of the run, e.g. LDPE")
    p.add_argument("--construction", required=True, help="a construction of the run, e.g. everted")
    add_beam_args(p, ("radius", "thickness"))
    p.add_argument(
        "--noise",
        type=quantity("length", "--noise"),
        help="sd of the displacement measurement, e.g. 0.5mm (default: the run's marker noise)",
    )
    p.add_argument(
        "--specimen",
        default="new",
        help="'new' (a new tube of the group, default), 'typical' (the group's median "
        "tube) or the name of a specimen of the run",
    )
    add_max_draws(p, help="use at most this many posterior draws")
    add_seed(p)
    add_json(p)
    p.set_defaults(func=_cmd_contact)


def _band(da, unit: str) -> dict:
    return {
        "mean": float(da.sel(stat="mean")),
        "q05": float(da.sel(stat="q05")),
        "q95": float(da.sel(stat="q95")),
        "unit": unit,
    }


def to_json(ds) -> dict:
    """The result of :func:`evertcal.calib.contact.contact` (one displacement) as plain JSON."""
    a = ds.attrs
    return {
        "load": _band(ds["load"], "N"),
        "buckled_probability": _band(ds["buckled_probability"], "1"),
        "tip_slope": _band(ds["tip_slope"], "1"),
        "tip_pose": {
            "x": _band(ds["tip_x"], "m"),
            "y": _band(ds["tip_y"], "m"),
            "theta": _band(ds["tip_theta"], "rad"),
        },
        "profile": {
            "position": [float(v) for v in ds["position"].values],
            "deflection": [
                _band(ds["profile"].isel(position=i), "m") for i in range(ds.sizes["position"])
            ],
        },
        "extrapolation": bool(ds["extrapolation"]),
        "warnings": list(a["warnings"]),
        "conditions": {
            k: {"value": a[k], "unit": u}
            for k, u in (
                ("displacement", "m"),
                ("length", "m"),
                ("pressure", "Pa"),
                ("radius", "m"),
                ("thickness", "m"),
            )
            if k in a
        },
        "model": {
            k: a[k]
            for k in (
                "material",
                "construction",
                "specimen",
                "collapse_law",
                "law",
                "draws",
                "noise_source",
            )
        },
    }


def _fmt(b: dict, k: float, digits: str = ".4g") -> str:
    return f"{b['mean'] * k:{digits}}  [{b['q05'] * k:{digits}}, {b['q95'] * k:{digits}}]"


def _print_human(doc: dict, ds) -> None:
    a = ds.attrs
    who = {"new": "a new tube of the group", "typical": "the group's median tube"}
    print(
        f"{a['material']}/{a['construction']}: L = {a['length'] * 1e3:.4g} mm, "
        f"p = {a['pressure'] / 1e3:.4g} kPa, R = {a['radius'] * 1e3:.4g} mm, "
        f"t = {a['thickness'] * 1e3:.4g} mm"
    )
    print(
        f"model: {a['collapse_law']} collapse law, curvature law {a['law']}; "
        f"{who.get(a['specimen'], 'specimen ' + a['specimen'])}; {a['draws']} posterior draws; "
        f"displacement noise {a['noise_median'] * 1e3:.3g} mm ({a['noise_source']})"
    )
    print(f"displacement          {a['displacement'] * 1e3:.4g} mm")
    print("                      mean  [90 % band]")
    print(f"force on obstacle     {_fmt(doc['load'], 1.0)} N")
    pb = doc["buckled_probability"]
    print(
        f"buckled probability   {100 * pb['mean']:.3g} %  "
        f"(Monte Carlo 90 %: {100 * pb['q05']:.3g}-{100 * pb['q95']:.3g} %)"
    )
    print(f"tip slope             {_fmt(doc['tip_slope'], 1.0)}")
    pose = doc["tip_pose"]
    print(f"tip pose x            {_fmt(pose['x'], 1e3)} mm")
    print(f"tip pose y            {_fmt(pose['y'], 1e3)} mm")
    print(f"tip rotation          {_fmt(pose['theta'], DEG, '.3g')} deg")
    print("profile: distance from the tip (mm) -> deflection (mm)")
    for x, b in zip(doc["profile"]["position"], doc["profile"]["deflection"], strict=True):
        print(f"  {x * 1e3:7.1f}   {_fmt(b, 1e3, '8.3f')}")


def _cmd_contact(args) -> int:
    import sys

    from ..calib import fit
    from ..calib.contact import contact

    run = fit.load_run(args.run)
    ds = contact(
        run,
        args.displacement,
        args.length,
        args.pressure,
        material=args.material,
        construction=args.construction,
        radius=args.radius,
        thickness=args.thickness,
        noise=args.noise,
        specimen=args.specimen,
        max_draws=args.max_draws,
        seed=args.seed,
    )
    doc = to_json(ds)
    if args.json:
        print(dumps(doc))
    else:
        _print_human(doc, ds)
    for w in doc["warnings"]:
        print(f"WARNING: {w}", file=sys.stderr)
    return 0
