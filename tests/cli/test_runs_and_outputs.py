"""Run files and outputs: nothing lost, nothing silent (issue 15).

Runs built by hand (the ``hand_run`` fixture) stand in for calibrations, so these run fast.
"""

import json
import math
import os
import stat

import numpy as np
import pytest

from evertcal import atomic
from evertcal.calib import fit
from evertcal.cli import main


def test_nan_r_hat_and_ess_are_not_usable_and_warned():
    diag = {"max_r_hat": math.nan, "min_ess_bulk": math.nan, "divergences": 0}
    errors = fit.diagnostic_errors(diag)
    assert errors == [
        "R-hat is nan: the draws hold NaN or a chain never moved",
        "bulk ESS is nan: the draws hold NaN or a chain never moved",
    ]
    warned = fit.diagnostic_warnings(diag)
    assert warned == [f"not usable: {e}" for e in errors]


def test_one_nan_r_hat_is_not_hidden_by_the_finite_ones(hand_run):
    run = hand_run(draws=50)
    run["posterior"]["collapse_scatter"].values[:] = 0.05  # a chain that never moved
    diag = fit.diagnostics(run)
    assert math.isnan(diag["max_r_hat"])
    assert fit.diagnostic_errors(diag)


def test_an_approximate_runs_r_hat_is_not_an_error():
    diag = {
        "max_r_hat": math.nan,
        "min_ess_bulk": 800.0,
        "divergences": 0,
        "method": "laplace",
        "pareto_k": 0.3,
        "note": "approximate posterior (laplace): R-hat and divergences do not apply to "
        "independent draws of one approximation",
    }
    assert fit.diagnostic_errors(diag) == []


def test_load_run_refuses_a_posterior_with_nan_and_names_it(hand_run, tmp_path):
    path = tmp_path / "run.nc"
    fit.save_run(hand_run(), path)
    import h5py

    with h5py.File(path, "r+") as fh:
        fh["posterior/modulus"][0, 3, 1] = np.nan
    with pytest.raises(fit.RunError, match=r"the posterior of 'modulus' holds 1 NaN"):
        fit.load_run(path)


def test_save_run_refuses_nan_draws(hand_run, tmp_path):
    with pytest.raises(fit.RunError, match=r"the posterior of 'collapse_scatter' holds 1 NaN"):
        fit.save_run(hand_run(nan_in="collapse_scatter"), tmp_path / "run.nc")
    assert not list(tmp_path.iterdir())


def test_summary_keys_are_the_labels_exactly(hand_run):
    run = hand_run(materials=("LD PE", "LDPE", "nylon"))
    keys = [k for k in fit.summary(run) if k.startswith("modulus[")]
    assert keys == ["modulus[LD PE]", "modulus[LDPE]", "modulus[nylon]"]


def test_calibrate_json_keeps_every_label(monkeypatch, hand_run, short_data, tmp_path, capsys):
    monkeypatch.setattr(
        fit, "calibrate", lambda *a, **k: hand_run(draws=200, materials=("LD PE", "LDPE"))
    )
    out = tmp_path / "run.nc"
    assert main(["calibrate", str(short_data), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"modulus[LD PE]", "modulus[LDPE]"} <= set(doc["parameters"])


@pytest.mark.parametrize(
    "damage", [(0.5, 4096), (0.3, 512), (0.8, 2048), (0.1, 64)], ids=lambda d: f"{d[0]}"
)
def test_a_damaged_run_file_is_a_run_error(hand_run, tmp_path, damage):
    path = tmp_path / "run.nc"
    fit.save_run(hand_run(draws=200), path)
    size = path.stat().st_size
    where, n = damage
    rng = np.random.default_rng(0)
    with open(path, "r+b") as fh:
        fh.seek(int(where * size))
        fh.write(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
    try:
        tree = fit.load_run(path)
    except fit.RunError as err:
        assert str(err).startswith(f"{path}: ")
    else:  # the bytes hit raw numbers only: then the values must still be finite
        fit.check_finite(tree)


def test_a_load_error_of_any_kind_is_a_run_error(monkeypatch, tmp_path, hand_run):
    import xarray as xr

    path = tmp_path / "run.nc"
    fit.save_run(hand_run(), path)

    def broken(*a, **k):
        raise KeyError("Unable to synchronously open object (bad symbol table node signature)")

    monkeypatch.setattr(xr, "open_datatree", broken)
    with pytest.raises(fit.RunError, match=r"not a readable run file \(KeyError: 'Unable"):
        fit.load_run(path)


@pytest.mark.parametrize("where", ["under-a-file", "a-folder", "unwritable"])
def test_unusable_out_is_refused_before_sampling(monkeypatch, short_data, tmp_path, capsys, where):
    called = []
    monkeypatch.setattr(fit, "calibrate", lambda *a, **k: called.append(1))
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    if where == "under-a-file":
        out, match = blocker / "run.nc", f"{blocker} is a file, not a folder"
    elif where == "a-folder":
        out, match = tmp_path, "is a folder; give a file name"
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        if os.geteuid() == 0:  # root writes into any folder: make the folder refuse

            def refuse(*args, **kwargs):
                raise PermissionError(13, "Permission denied")

            monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)
        out, match = locked / "run.nc", "run.nc: cannot be written (Permission denied)"
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(short_data), "--out", str(out)])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err
    assert not called


def test_check_writable_messages(tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(ValueError, match=r"cannot be written: .* is a file, not a folder"):
        atomic.check_writable(f / "sub" / "run.nc")
    with pytest.raises(ValueError, match=r"is a folder; give a file name"):
        atomic.check_writable(tmp_path)
    assert atomic.check_writable(tmp_path / "new" / "run.nc") == tmp_path / "new" / "run.nc"
    assert [p.name for p in (tmp_path / "new").iterdir()] == []


def test_compare_the_same_run_twice_says_so(hand_run, tmp_path, capsys):
    path = fit.save_run(hand_run(), tmp_path / "a.nc")
    (tmp_path / "b.nc").symlink_to(path)
    for second in (str(path), str(tmp_path / "b.nc")):
        with pytest.raises(SystemExit):
            main(["compare", str(path), second])
        err = capsys.readouterr().err
        assert "the same run was given twice" in err
        assert "got 1 run" not in err


def test_run_files_respect_the_umask(hand_run, tmp_path):
    old = os.umask(0o022)
    try:
        path = fit.save_run(hand_run(), tmp_path / "run.nc")
        assert stat.S_IMODE(path.stat().st_mode) == 0o644
        os.umask(0o077)
        fit.save_run(hand_run(), path)
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    finally:
        os.umask(old)


def test_stale_temporaries_are_named_and_cleaned_on_the_next_write(hand_run, tmp_path):
    import subprocess
    import sys

    path = tmp_path / "run.nc"
    # a write killed outright leaves its temporary behind, named after it and its process
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    pid = int(dead.stdout)
    stale = tmp_path / f".run.nc.partial-{atomic._host()}-{pid}-abc123.tmp"
    stale.write_bytes(b"half a run")
    mine = tmp_path / f".run.nc.partial-{atomic._host()}-{os.getpid()}-live.tmp"
    mine.write_bytes(b"a write in progress")
    other = tmp_path / f".other.nc.partial-{atomic._host()}-{pid}-abc123.tmp"
    other.write_bytes(b"another file's")
    assert atomic.stale_temporaries(path) == [stale]
    fit.save_run(hand_run(), path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([mine.name, other.name, "run.nc"])


def test_an_interrupted_write_removes_its_temporary(tmp_path):
    target = tmp_path / "x.json"
    with pytest.raises(KeyboardInterrupt), atomic.atomic_path(target) as tmp:
        tmp.write_text("{")
        assert tmp.name.startswith(".x.json.partial-")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_progress_goes_to_stderr_under_json(monkeypatch, short_data, tmp_path, capsys):
    import pymc as pm

    seen = {}

    def sample(**kwargs):
        seen["progressbar"] = kwargs["progressbar"]
        print("Sampling... 50%")  # rich's progress bar writes to sys.stdout
        raise RuntimeError("stop here")

    monkeypatch.setattr(pm, "sample", sample)
    with pytest.raises(RuntimeError, match="stop here"):
        main(["calibrate", str(short_data), "--out", str(tmp_path / "r.nc"), "--json"])
    out, err = capsys.readouterr()
    assert seen == {"progressbar": True}
    assert out == ""
    assert "Sampling... 50%" in err
