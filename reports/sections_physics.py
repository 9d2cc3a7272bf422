"""The report's physics table: which loads, geometry, error models and discrepancy each run had.

One row per run, read from the run's physics record
(:func:`evertcal.calib.physics.run_record`, rebuilt for a run saved before the
record existed). A run fitted without self-weight is named below the table, so a
reader sees that its deflections and collapse factors are of a weightless tube.
"""

from __future__ import annotations

from ..calib.physics import run_record
from .html import table
from .report_common import esc

__all__ = ["physics_section"]

HEADER = ["run", "loads", "geometry", "error models", "discrepancy"]


def physics_section(runs: dict) -> str:
    """The physics table of ``runs`` (name -> run) and a note on neglected self-weight."""
    rows, neglected = [], []
    for name, run in runs.items():
        r = run_record(run)
        rows.append(
            [
                name,
                r.get("loads", ""),
                r.get("geometry", ""),
                r.get("error_models", ""),
                r.get("discrepancy", ""),
            ]
        )
        if r.get("self_weight", "neglected") != "on":
            neglected.append(name)
    body = table(HEADER, rows, left=5)
    if neglected:
        names = ", ".join(esc(n) for n in neglected)
        body += (
            f"<p>Self-weight was neglected in {names}: the tube is weightless in the "
            "model (w = 0), so a weight the real tube carries is absorbed into its "
            "modulus and collapse factors.</p>"
        )
    return body
