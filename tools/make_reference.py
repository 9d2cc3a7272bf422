"""Write the high-precision reference sample used by ``evertcal bench forward``.

h(xi_L) and g(xi_L) for both curvature laws at a fixed sample of xi_L, from
mpmath at 60 significant digits (see fit_tables.py for the method). The
sample spans the wrinkled range and reaches to within 1e-12 of pi, where the
relation loses about 36 digits to cancellation, hence the working precision.
"""

from __future__ import annotations

import json
from pathlib import Path

import fit_tables as ft
import mpmath as mp


def sample() -> list[float]:
    wrinkled = [float(mp.pi / 2 + (mp.pi / 2) * (k / 24) ** 2) for k in range(1, 24)]
    near = [float(mp.pi - mp.mpf(10) ** -e) for e in range(3, 13)]
    return sorted(wrinkled + near)


def main(path: Path) -> None:
    mp.mp.dps = 60
    rows = []
    for xi in sample():
        x = mp.mpf(xi)
        row = {"xi": xi}
        for law in ("comer", "seed-eq8"):
            h, g, _, _ = ft.node_values(x, law)
            row[f"h:{law}"] = mp.nstr(h, 30)
            row[f"g:{law}"] = mp.nstr(g, 30)
        rows.append(row)
        print(xi, row["h:comer"], flush=True)
    doc = {"source": "tools/make_reference.py, mpmath dps 60", "rows": rows}
    path.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main(Path(__file__).resolve().parents[1] / "bench" / "data" / "forward_reference.json")
