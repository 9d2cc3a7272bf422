"""``evertcal forward``: one configuration through the forward model.

Prints the tip deflection, slope and angle, the root stress, the collapse load and
the collapse margin (``--json``: SI units).
"""

from __future__ import annotations

import math

from ..jsonout import dumps
from .args import CURVATURE_LAWS, add_beam_args, add_choice, add_json

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``forward`` subparser to ``sub``."""
    p = sub.add_parser("forward", help="tip deflection, slope, root stress and collapse margin")
    add_beam_args(p)
    add_choice(p, "--law", choices=CURVATURE_LAWS, metavar="LAW", default="comer")
    add_json(p)
    p.set_defaults(func=_cmd_forward)


def _cmd_forward(args) -> int:
    from .. import forward as fw

    beam = (args.load, args.length, args.pressure, args.radius, args.thickness)
    y = float(fw.tip_deflection(*beam, args.modulus, law=args.law))
    slope = float(fw.tip_slope(*beam, args.modulus, law=args.law))
    stress = float(fw.root_stress(*beam))
    qmax = float(fw.collapse_load(args.length, args.pressure, args.radius))
    margin = float(fw.collapse_margin(args.load, args.length, args.pressure, args.radius))
    out = {
        "tip_deflection": {"value": y, "unit": "m"},
        # dy/dx at the tip, and its angle arctan(dy/dx) (pi/2 for an infinite slope)
        "tip_slope": {"value": slope, "unit": "1"},
        "tip_angle": {"value": math.atan(slope), "unit": "rad"},
        "root_stress": {"value": stress, "unit": "Pa"},
        "collapse_load": {"value": qmax, "unit": "N"},
        "collapse_margin": {"value": margin, "unit": "1"},
        "law": args.law,
        "collapsed": bool(margin <= 0),
    }
    if args.json:
        print(dumps(out))
        return 0
    print(f"law              {args.law}")
    if margin <= 0:
        print(f"COLLAPSED: the load exceeds Q_max = {qmax:.4g} N by {-100 * margin:.1f} %")
    print(f"tip deflection   {y * 1e3:.4g} mm")
    # the slope is dy/dx; its angle is arctan of it (90 deg for an infinite slope)
    print(f"tip slope        {slope:.4g} (angle {math.degrees(math.atan(slope)):.3g} deg)")
    print(f"root stress      {stress / 1e6:.4g} MPa")
    print(f"collapse load    {qmax:.4g} N (Q_max = pi p R^3 / L)")
    print(f"margin           {100 * margin:.2f} % of the collapse moment in reserve")
    return 0
