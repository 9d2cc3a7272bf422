"""The report's validation-against-the-seed and provenance sections."""

from __future__ import annotations

import platform
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version

from .html import table
from .report_common import fmt_mean
from .sections_diagnostics import STUDY_SECTION
from .seed_validation import seed_validation_rows

__all__ = ["provenance_section", "validation_section"]


def validation_section(ds) -> str:
    """Each number the seed reports beside the same number from the data."""
    rows = []
    for r in seed_validation_rows(ds):
        unit = r["unit"]
        seed = f"{r['seed']:.4g} {unit}"
        if r["here"] is None:
            here, diff = "-", "-"
        else:
            here = fmt_mean(r["here"], r["se"], unit=unit)
            diff = fmt_mean(r["here"] - r["seed"], r["se"], unit=unit)
        group = ", ".join(x for x in (r["material"], r["construction"]) if x)
        rows.append([r["quantity"], r["scene"], group, r["at"], seed, here, diff, r["note"]])
    return (
        table(
            ["quantity", "scene", "group", "at", "seed", "here ± s.e.", "here - seed", "from"],
            rows,
            left=4,
        )
        + '<p class="note">"here": the same number computed from these data, ± its standard '
        "error over the steps, sweeps or markers it averages (± inf from a single one). Errors "
        "are of eq. 1 at the tensile modulus, as in the seed; collapse percentages are the swept "
        "variable at the collapsed step over its theoretical value, and the averages over all "
        "experiments are mean collapse factors (Q L / pi p R^3 at collapse); collapse "
        "displacements are the tip deflections at the last held step. Relative obstacle errors "
        "are sum |error| / sum |deflection| per step, a definition the seed does not state.</p>"
        + consistency_table(ds)
    )


def _bundled(ds) -> bool:
    """Whether ``ds`` is the bundled synthetic dataset (by its file's SHA-256)."""
    import hashlib

    from ..datasets import default_path

    digest = hashlib.sha256(default_path().read_bytes()).hexdigest()
    return ds is not None and ds.attrs.get("sha256", "") == digest


def consistency_table(ds=None) -> str:
    """The seed's own evidence on its collapse claim: moment against displacement."""
    from ..datasets.seed import collapse_consistency

    c = collapse_consistency()
    m, d = c["moment_fraction"], c["displacement"]
    rows = [
        [
            "moment fraction (critical moment / pi p R^3)",
            ", ".join(f"{v:.3f}" for v in m["values"]),
            f"{m['mean']:.3f}",
            f"{m['cv']:.1%}",
        ],
        [
            "tip displacement at collapse, mm",
            ", ".join(f"{v * 1e3:.0f}" for v in d["values"]),
            f"{d['mean'] * 1e3:.1f}",
            f"{d['cv']:.1%}",
        ],
    ]
    verdict = "moment" if m["cv"] < d["cv"] else "displacement"
    return (
        f"<h3>What the seed's own numbers say ({c['material']}, {c['construction']})</h3>"
        + table(
            ["quantity", "load, length, pressure sweep", "mean", "CV across sweeps"], rows, left=2
        )
        + f'<p class="note">The seed concludes that a displacement law describes buckling better. '
        f"Across its three sweeps the {verdict} at collapse is the more consistent: a CV of "
        f"{m['cv']:.1%} for the moment fraction against {d['cv']:.1%} for the displacement "
        f"(within-sweep tube-to-tube SDs of the displacement "
        f"{', '.join(f'{v * 1e3:.0f}' for v in c['displacement_sd_within'])} mm). Three sweep "
        f"means decide little: the variance ratio {c['variance_ratio']:.1f} has a one-sided "
        f"p-value of {c['p_value']:.2f} under F(2, 2), which needs about 19 for 5 %. Neither law "
        "is settled by the seed's tubes; the collapse-law comparison of this report weighs the "
        "data. How often such a comparison names the true law decisively, over 50 synthetic "
        "datasets per law at the seed's design and at one with a load sweep at 0.508 m added, "
        f"is in the README's section &ldquo;{STUDY_SECTION}&rdquo; (evertcal study power)."
        + (
            " These are the bundled synthetic data, whose generator encodes the seed's claim "
            "(a displacement law) for this group: a verdict on them shows what the comparison "
            "recovers, not how real tubes fail."
            if _bundled(ds)
            else ""
        )
        + "</p>"
    )


def _version(pkg: str) -> str:
    try:
        return version(pkg)
    except PackageNotFoundError:
        return "not installed"


def provenance_section(runs: dict, ds, extra: dict | None) -> str:
    """Versions, settings, data hash and dates."""
    rows = [
        ["report created (UTC)", datetime.now(UTC).isoformat(timespec="seconds")],
        ["data", ds.attrs.get("source", "")],
        ["data SHA-256", ds.attrs.get("sha256", "")],
        ["python", platform.python_version()],
    ]
    pkgs = ("evertcal", "numpy", "scipy", "xarray", "pymc", "pytensor", "arviz", "nutpie")
    rows += [[pkg, _version(pkg)] for pkg in (*pkgs, "matplotlib")]
    rows += [[k, v] for k, v in (extra or {}).items()]
    for n, t in runs.items():
        same = t.attrs.get("data_sha256", "") == ds.attrs.get("sha256", "")
        rows += [
            [f"run {n}: created (UTC)", t.attrs.get("created_utc", "")],
            [f"run {n}: evertcal", t.attrs.get("evertcal_version", "")],
            [f"run {n}: settings", t.attrs.get("settings", "")],
            [f"run {n}: sampler", t.attrs.get("sampler", "")],
            [
                f"run {n}: data SHA-256",
                t.attrs.get("data_sha256", "") + ("" if same else " (not the data above)"),
            ],
        ]
    return table(["item", "value"], rows, left=2)
