"""The ``sweep`` command: scheduler and workers, resume, errors, progress, a killed process.

The run is built by hand (:func:`evertcal.testing.hand_run`) and saved with a grid file;
the store the command writes is checked against the grid evaluated in memory
(the ``sweep_reference`` and ``quantile_reference`` fixtures of tests/conftest.py).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
import zarr

from evertcal.calib import fit
from evertcal.calib import sweep as sw
from evertcal.testing import hand_run

MATERIALS = ["ldpe", "nylon"]


def make_run(collapse_law="load", n_chain=2, n_draw=60, seed=1):
    """The shared hand-made run, without calibration data, under lower-case labels."""
    return hand_run(
        collapse_law, chains=n_chain, draws=n_draw, seed=seed, materials=MATERIALS, data=False
    )


# The grid write_inputs writes as YAML, as a mapping (GRID of tests/calib/test_sweep.py).
GRID = {
    "material": "ldpe",
    "construction": "everted",
    "load": {"start": 0.0, "stop": 0.3, "num": 13, "unit": "N"},
    "length": ["0.25 m", "0.3 m", "0.35 m"],
    "pressure": "10.34 kPa",
    "radius": "12.7 mm",
    "thickness": "0.0508 mm",
}


def read(path) -> xr.Dataset:
    with xr.open_zarr(path, consolidated=False) as ds:
        return ds.load()


def write_inputs(tmp_path, collapse_law="load"):
    run_path = fit.save_run(make_run(collapse_law), tmp_path / "run.nc")
    grid_path = tmp_path / "grid.yaml"
    grid_path.write_text(
        "material: ldpe\nconstruction: everted\n"
        "load: {start: 0, stop: 0.3, num: 13, unit: N}\n"
        "length: [0.25 m, 0.3 m, 0.35 m]\n"
        "pressure: 10.34 kPa\nradius: 12.7 mm\nthickness: 0.0508 mm\n"
    )
    return run_path, grid_path


def test_cli_sweep_passes_scheduler_and_resumes(
    tmp_path, client, monkeypatch, capsys, sweep_reference, quantile_reference
):
    from evertcal import cli

    calls = []

    def fake_make_client(scheduler=None, workers=None):
        calls.append((scheduler, workers))
        return client

    monkeypatch.setattr(sw, "make_client", fake_make_client)
    monkeypatch.setattr(sw, "_close", lambda c: None)  # the fixture's client stays open
    run_path, grid_path = write_inputs(tmp_path)
    out = tmp_path / "cli.zarr"
    argv = ["sweep", str(run_path), "--grid", str(grid_path), "--out", str(out), "--chunk", "6"]
    assert cli.main([*argv, "--scheduler", "tcp://10.9.8.7:8786"]) == 0
    assert calls == [("tcp://10.9.8.7:8786", None)]
    text = capsys.readouterr()
    assert "7 computed, 0 already done" in text.out  # 13 x 3 in (2, 3) chunks
    assert "sweep [" in text.err and "7/7 chunks" in text.err
    _, y = sweep_reference(make_run(), GRID)
    ds = read(out)
    np.testing.assert_array_equal(ds["tip_deflection_q95"].values, quantile_reference(y, 0.95))
    assert ds.attrs["run_path"] == str(run_path.resolve())
    assert ds.attrs["grid_yaml"] == grid_path.read_text()

    assert cli.main([*argv, "--workers", "2", "--quiet"]) == 0
    assert calls[-1] == (None, 2)
    text = capsys.readouterr()
    assert "0 computed, 7 already done" in text.out
    # --quiet: no progress bar; the hand-made run has no calibration data to check the grid
    # against, which is said
    assert text.err == (
        "WARNING: extrapolation unknown: the run carries no calibration data, so whether the "
        "grid lies inside the calibrated range cannot be checked\n"
    )


def test_cli_sweep_errors(tmp_path, capsys):
    from evertcal import cli

    run_path, grid_path = write_inputs(tmp_path)
    grid_path.write_text(grid_path.read_text().replace("12.7 mm", "12.7"))
    with pytest.raises(SystemExit) as err:
        cli.main(["sweep", str(run_path), "--grid", str(grid_path), "--out", str(tmp_path / "o")])
    assert err.value.code == 2
    assert "radius: '12.7' has no unit" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        cli.main(["sweep", str(run_path), "--grid", str(grid_path), "--out", "o", "--chunk", "0"])
    assert err.value.code == 2
    assert "--chunk must be an integer >= 1, got '0'" in capsys.readouterr().err


def test_progress_bar_lines():
    from evertcal.cli.sweep import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar(stream, width=10)
    info = {"done": 5, "total": 10, "computed": 5, "evaluations": 2e6, "elapsed": 2.0}
    bar(info)
    bar({**info, "done": 10, "computed": 10, "evaluations": 4e6, "elapsed": 4.0})
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("sweep [#####     ] 5/10 chunks  50.0% 1e+06 eval/s, 2s left")
    assert lines[-1].startswith("sweep [##########] 10/10 chunks 100.0% 1e+06 eval/s, 0s left")


@pytest.mark.slow
def test_killed_sweep_process_resumes_bit_identical(tmp_path, client):
    """SIGKILL a real `evertcal sweep` process mid-way, then resume in-process."""
    run_path, grid_path = write_inputs(tmp_path, "displacement")
    out = tmp_path / "killed.zarr"
    spec = {**GRID, "load": {"start": 0.0, "stop": 0.3, "num": 40, "unit": "N"}}
    grid_path.write_text(json.dumps(spec))  # JSON is YAML
    cmd = [sys.executable, "-m", "evertcal", "sweep", str(run_path), "--grid", str(grid_path)]
    cmd += ["--out", str(out), "--workers", "1", "--chunk", "3", "--quiet"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "done").exists():
                done = int(np.asarray(zarr.open_array(str(out), path="done", mode="r")[:]).sum())
                if done >= 4:
                    break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    done_before = set(np.flatnonzero(read(out)["done"].values).tolist())
    assert 4 <= len(done_before) < 40
    grid = sw.parse_grid(spec)
    run = fit.load_run(run_path)
    result = sw.sweep(run, grid, out, client=client, chunk=3)
    assert set(result["computed"]) == set(range(40)) - done_before
    full = tmp_path / "full.zarr"
    sw.sweep(run, grid, full, client=client, chunk=3)
    a, b = read(full), read(out)
    for name in sw.STATISTICS:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_cli_sweep_interrupted(tmp_path, client, monkeypatch, capsys):
    from evertcal import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "make_client", lambda scheduler=None, workers=None: client)
    monkeypatch.setattr(sw, "_close", lambda c: None)
    monkeypatch.setattr(sw, "sweep", interrupted)
    run_path, grid_path = write_inputs(tmp_path)
    out = tmp_path / "o.zarr"
    assert cli.main(["sweep", str(run_path), "--grid", str(grid_path), "--out", str(out)]) == 130
    assert "rerun the same command to resume" in capsys.readouterr().err
