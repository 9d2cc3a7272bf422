"""Shared fixtures of the report tests: short real calibration runs, saved, and their reports.

Sampling is slow (tens of seconds a run), so the runs and the reports written from them
are made once per session, and only by the tests that ask for them (all marked slow).
"""

import csv

import pytest

from evertcal.datasets import default_materials_path, default_path

SHORT = {"draws": 100, "tune": 150, "chains": 2, "progress": False}


@pytest.fixture(scope="session")
def bundled_runs(tmp_path_factory):
    """Both collapse laws fitted to the bundled data: {law: saved run path}."""
    from evertcal.calib import fit
    from evertcal.calib.model import Settings
    from evertcal.datasets import load_default

    ds = load_default()
    d = tmp_path_factory.mktemp("bundled_runs")
    return {
        law: fit.save_run(fit.calibrate(ds, Settings(law), **SHORT), d / f"run_{law}.nc")
        for law in ("load", "displacement")
    }


@pytest.fixture(scope="session")
def bundled_report(bundled_runs, tmp_path_factory):
    """The report of both bundled runs, written through the command line; its directory."""
    from evertcal.cli import main

    out = tmp_path_factory.mktemp("bundled_report")
    bench = tmp_path_factory.mktemp("bench")
    assert main(["bench", "forward", "--quick", "--json", "--out", str(bench)]) == 0
    args = ["report", str(bundled_runs["load"]), str(bundled_runs["displacement"])]
    args += ["--data", str(default_path()), "--materials", str(default_materials_path())]
    args += ["--bench", str(bench / "bench_forward.json")]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def one_scene_csv(tmp_path_factory):
    """The bundled load-sweep rows alone, one specimen per material x construction."""
    with open(default_path(), newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    col = {name: i for i, name in enumerate(head)}
    first = {}
    keep = []
    for r in body:
        if r[col["scene"]] != "load_sweep":
            continue
        key = (r[col["material"]], r[col["construction"]])
        if first.setdefault(key, r[col["specimen"]]) == r[col["specimen"]]:
            keep.append(r)
    path = tmp_path_factory.mktemp("one_scene") / "load_sweep.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows([head, *keep])
    return path


@pytest.fixture(scope="session")
def one_scene_run(one_scene_csv):
    """The load law fitted to the one-scene data: the saved run's path."""
    from evertcal.calib import fit
    from evertcal.calib.model import Settings
    from evertcal.datasets import load

    ds = load(one_scene_csv, materials=default_materials_path())
    return fit.save_run(
        fit.calibrate(ds, Settings("load"), **SHORT), one_scene_csv.with_name("run_load.nc")
    )
