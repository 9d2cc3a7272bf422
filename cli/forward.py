"""``evertcal forward``: one configuration through the forward model.

Prints the tip deflection, slope and angle, the root stress, the collapse load and
the collapse margin (``--json``: SI units). With ``--weight-per-length`` every one
of them includes the tube's self-weight w: the moment is Q x + w x^2 / 2, the tip
deflection and slope are measured from the unloaded tube, already sagging under its
weight (the sag itself is printed beside them), and the collapse load is what the tip
can still carry, pi p R^3 / L - w L / 2.

``--geometry elastica`` solves the large-rotation cantilever instead (the moment arm is
the deformed horizontal distance to the load, :mod:`evertcal.forward.elastica`): the tip
deflection is vertical, the horizontal shortening and the root moment Q X(L) are printed
beside it, and the root stress and collapse margin use that root moment. Under eq. 1 the
root moment stays below pi p R^3 for every load, so the deflection is finite beyond the
small-rotation Q_max (printed for reference). With ``--weight-per-length`` the elastica
carries its weight too (:mod:`evertcal.forward.elastica_weight`): the deflection, angle,
slope and shortening are measured from the unloaded, sagging tube (its sag printed
beside them) and the root moment is the total, load and weight.
"""

from __future__ import annotations

import math

from ..jsonout import dumps
from .args import CURVATURE_LAWS, add_beam_args, add_choice, add_json, quantity

__all__ = ["GEOMETRIES", "register"]

GEOMETRIES = ("small", "elastica")


def register(sub) -> None:
    """Add the ``forward`` subparser to ``sub``."""
    p = sub.add_parser("forward", help="tip deflection, slope, root stress and collapse margin")
    add_beam_args(p)
    p.add_argument(
        "--weight-per-length",
        type=quantity("force per length", "--weight-per-length"),
        default=0.0,
        help="self-weight of the tube and what it carries (an everted tube's tail), "
        "e.g. 0.07N/m, or a mass per length such as 7.5g/m (its weight under standard "
        "gravity); default 0, the weightless tube",
    )
    add_choice(p, "--law", choices=CURVATURE_LAWS, metavar="LAW", default="comer")
    add_choice(
        p,
        "--geometry",
        choices=GEOMETRIES,
        metavar="GEOMETRY",
        default="small",
        help="small rotation (the seed's eq. 1 beam) or the elastica (large rotation, the "
        "moment arm the deformed horizontal distance)",
    )
    add_json(p)
    p.set_defaults(func=_cmd_forward)


def _cmd_forward(args) -> int:
    if args.geometry == "elastica":
        return _cmd_elastica(args)
    from .. import forward as fw

    w = args.weight_per_length
    weight = {"weight_per_length": w}
    beam = (args.load, args.length, args.pressure, args.radius, args.thickness)
    y = float(fw.tip_deflection(*beam, args.modulus, law=args.law, **weight))
    slope = float(fw.tip_slope(*beam, args.modulus, law=args.law, **weight))
    stress = float(fw.root_stress(*beam, **weight))
    qmax = float(fw.collapse_load(args.length, args.pressure, args.radius, **weight))
    margin = float(fw.collapse_margin(*beam[:4], **weight))
    sag = float(fw.self_weight_tip_deflection(w, *beam[1:], args.modulus, law=args.law))
    out = {
        # measured from the unloaded tube, which sags under its own weight when w > 0
        "tip_deflection": {"value": y, "unit": "m"},
        # dy/dx at the tip, and its angle arctan(dy/dx) (pi/2 for an infinite slope)
        "tip_slope": {"value": slope, "unit": "1"},
        "tip_angle": {"value": math.atan(slope), "unit": "rad"},
        "root_stress": {"value": stress, "unit": "Pa"},
        "collapse_load": {"value": qmax, "unit": "N"},
        "collapse_margin": {"value": margin, "unit": "1"},
        "weight_per_length": {"value": w, "unit": "N/m"},
        # the unloaded tube's tip sag under its own weight, y(0, w); 0 without weight
        "self_weight_sag": {"value": sag, "unit": "m"},
        "measured_from": "unloaded, sagging" if w > 0 else "unloaded, straight",
        "law": args.law,
        "geometry": "small",
        "collapsed": bool(margin <= 0),
    }
    if args.json:
        print(dumps(out))
        return 0
    print(f"law              {args.law}")
    if w > 0 and math.isinf(sag):
        print(f"self-weight      {w:.4g} N/m: more than the unloaded tube can carry")
    elif w > 0:
        print(
            f"self-weight      {w:.4g} N/m: the unloaded tube sags {sag * 1e3:.4g} mm at the "
            "tip; deflection and slope below are measured from that sagging state"
        )
    else:
        print("self-weight      neglected (--weight-per-length to include it)")
    if margin <= 0:
        if qmax <= 0:
            own = 0.5 * w * args.length**2 / (math.pi * args.pressure * args.radius**3)
            print(
                "COLLAPSED under its own weight: its root moment w L^2 / 2 exceeds "
                f"pi p R^3 by {100 * (own - 1):.1f} %"
            )
        else:
            print(f"COLLAPSED: the load exceeds Q_max = {qmax:.4g} N by {-100 * margin:.1f} %")
    print(f"tip deflection   {y * 1e3:.4g} mm")
    # the slope is dy/dx; its angle is arctan of it (90 deg for an infinite slope)
    print(f"tip slope        {slope:.4g} (angle {math.degrees(math.atan(slope)):.3g} deg)")
    print(f"root stress      {stress / 1e6:.4g} MPa")
    if w > 0:
        print(f"collapse load    {qmax:.4g} N (Q_max = pi p R^3 / L - w L / 2)")
    else:
        print(f"collapse load    {qmax:.4g} N (Q_max = pi p R^3 / L)")
    print(f"margin           {100 * margin:.2f} % of the collapse moment in reserve")
    return 0


def _cmd_elastica(args) -> int:
    from .. import forward as fw

    w = args.weight_per_length
    beam = (args.load, args.length, args.pressure, args.radius, args.thickness)
    e = fw.elastica_tip(*beam, args.modulus, law=args.law, weight_per_length=w)
    y, short = float(e.tip_deflection), float(e.horizontal_shortening)
    ratio = abs(float(e.root_moment_ratio))
    sag = 0.0
    if w > 0:
        # the root moment of load and weight, ratio pi p R^3: the stress of that moment
        unloaded = fw.elastica_tip(
            0.0,
            *beam[1:],
            args.modulus,
            law=args.law,
            weight_per_length=w,
            relative_to_unloaded=False,
        )
        sag = float(unloaded.tip_deflection)
        moment = ratio * math.pi * args.pressure * args.radius**3
        stress = (
            float(fw.root_stress(moment / args.length, *beam[1:])) if math.isfinite(y) else math.inf
        )
    else:
        # the root moment is Q X(L): the stress at the root is that of a beam of length X(L)
        arm = args.length - short
        stress = (
            float(fw.root_stress(args.load, arm, *beam[2:])) if math.isfinite(arm) else math.inf
        )
    qmax = float(fw.collapse_load(args.length, args.pressure, args.radius))
    margin = 1.0 - ratio
    out = {
        "tip_deflection": {"value": y, "unit": "m"},
        "horizontal_shortening": {"value": short, "unit": "m"},
        "tip_slope": {"value": float(e.tip_slope), "unit": "1"},
        "tip_angle": {"value": float(e.tip_angle), "unit": "rad"},
        "root_moment_ratio": {"value": ratio, "unit": "1"},
        "root_stress": {"value": stress, "unit": "Pa"},
        # the small-rotation collapse load pi p R^3 / L, for reference
        "collapse_load": {"value": qmax, "unit": "N"},
        "collapse_margin": {"value": margin, "unit": "1"},
        "weight_per_length": {"value": w, "unit": "N/m"},
        # the unloaded tube's tip sag under its own weight (the elastica's); 0 without weight
        "self_weight_sag": {"value": sag, "unit": "m"},
        "measured_from": "unloaded, sagging" if w > 0 else "unloaded, straight",
        "law": args.law,
        "geometry": "elastica",
        "collapsed": bool(margin <= 0),
    }
    if args.json:
        print(dumps(out))
        return 0
    print(f"law              {args.law}")
    if w > 0 and math.isinf(sag):
        print(
            f"geometry         elastica (large rotation; self-weight {w:.4g} N/m: more than "
            "the unloaded tube can carry)"
        )
    elif w > 0:
        print(
            f"geometry         elastica (large rotation; self-weight {w:.4g} N/m: the unloaded "
            f"tube sags {sag * 1e3:.4g} mm at the tip; the values below are measured from it)"
        )
    else:
        print("geometry         elastica (large rotation; self-weight neglected)")
    if margin <= 0:
        print("COLLAPSED: the root moment Q X(L) reached pi p R^3")
    print(f"tip deflection   {y * 1e3:.4g} mm (vertical)")
    print(f"shortening       {short * 1e3:.4g} mm (horizontal, L - X(L))")
    angle = math.degrees(float(e.tip_angle))
    print(f"tip angle        {angle:.4g} deg (slope {float(e.tip_slope):.4g})")
    what = "Q X(L) + the weight's" if w > 0 else "Q X(L)"
    print(f"root moment      {100 * ratio:.4g} % of pi p R^3 ({what})")
    print(f"root stress      {stress / 1e6:.4g} MPa")
    print(
        f"Q_max            {qmax:.4g} N (small rotation, pi p R^3 / L; load / Q_max "
        f"{args.load / qmax:.4g})"
    )
    print(f"margin           {100 * margin:.2f} % of the collapse moment in reserve")
    return 0
