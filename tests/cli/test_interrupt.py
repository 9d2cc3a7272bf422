"""Ctrl-C during a calibration writes nothing and leaves an existing run untouched (issue 15).

The fast tests stop the calibration at each stage by monkeypatching (the model build, a
sampler that swallows the KeyboardInterrupt and returns the draws so far, as PyMC's and
nutpie's do, the posterior predictive, the write); the slow ones send a real SIGINT to a
``python -m evertcal calibrate`` process.
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from evertcal.calib import fit
from evertcal.cli import main

GOOD = b"a good run that must survive\n"


@pytest.fixture
def existing(tmp_path):
    path = tmp_path / "run.nc"
    path.write_bytes(GOOD)
    return path


def calibrate_args(data, out, *extra):
    return ["calibrate", str(data), "--out", str(out), "--draws", "5", "--tune", "5", *extra]


def assert_interrupted(code, capsys, existing):
    err = capsys.readouterr().err
    assert code == 130
    assert f"interrupted; nothing written; the existing {existing} is untouched" in err
    assert "Traceback" not in err
    assert existing.read_bytes() == GOOD  # the same file, never rewritten: not regenerated
    assert sorted(p.name for p in existing.parent.iterdir()) == ["data.csv", "run.nc"]


def test_interrupt_while_building_the_model(monkeypatch, short_data, existing, capsys):

    def build(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(fit, "build_model", build)
    assert_interrupted(main(calibrate_args(short_data, existing)), capsys, existing)


@pytest.mark.parametrize("stage", ["tuning", "drawing"])
def test_a_sampler_that_swallows_the_interrupt_writes_nothing(
    monkeypatch, short_data, existing, capsys, stage, hand_run
):
    import pymc as pm

    def sample(*, draws, **kwargs):
        # what pm.sample does on Ctrl-C: stop, and return what it has
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
        return hand_run(draws=0 if stage == "tuning" else max(1, draws // 2))

    monkeypatch.setattr(pm, "sample", sample)
    assert_interrupted(main(calibrate_args(short_data, existing)), capsys, existing)


def test_fewer_draws_than_asked_is_never_a_run(monkeypatch, short_data, hand_run):
    import pymc as pm

    from evertcal.datasets import load

    monkeypatch.setattr(pm, "sample", lambda **kw: hand_run(draws=3))
    with pytest.raises(KeyboardInterrupt, match="the sampler returned 3 of 5 draws"):
        fit.calibrate(load(short_data), draws=5, tune=5, progress=False)


def test_an_error_after_the_interrupt_is_the_interrupt(monkeypatch, short_data, existing, capsys):
    # a sampler failing on its aborted state (the IndexError of sample_posterior_predictive)
    import pymc as pm

    def sample(**kwargs):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
        raise IndexError("index 0 is out of bounds for axis 0 with size 0")

    monkeypatch.setattr(pm, "sample", sample)
    assert_interrupted(main(calibrate_args(short_data, existing)), capsys, existing)


def test_interrupt_in_the_posterior_predictive(monkeypatch, short_data, existing, capsys, hand_run):
    import pymc as pm

    def ppc(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(pm, "sample", lambda *, draws, **kw: hand_run(draws=draws))
    monkeypatch.setattr(fit, "observed_terms", ppc)  # log-likelihood and replicates
    assert_interrupted(main(calibrate_args(short_data, existing)), capsys, existing)


def test_interrupt_while_writing(monkeypatch, short_data, existing, capsys, hand_run):
    import xarray as xr

    monkeypatch.setattr(fit, "calibrate", lambda *a, **k: hand_run(draws=5))
    real = xr.DataTree.to_netcdf

    def half_written(self, path, **kwargs):
        real(self, path, **kwargs)
        with open(path, "r+b") as fh:
            fh.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.DataTree, "to_netcdf", half_written)
    assert_interrupted(main(calibrate_args(short_data, existing)), capsys, existing)


def test_interrupt_with_no_existing_run_says_nothing_written(
    monkeypatch, short_data, tmp_path, capsys
):
    monkeypatch.setattr(
        fit, "build_model", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt)
    )
    out = tmp_path / "new.nc"
    assert main(calibrate_args(short_data, out)) == 130
    err = capsys.readouterr().err
    assert "evertcal calibrate: interrupted; nothing written\n" in err
    assert not out.exists()


def _interrupt(data, out, cwd, extra, marker, delay):
    """Run a calibration, send SIGINT ``delay`` s after ``marker`` shows on its stderr."""
    import threading

    with subprocess.Popen(
        [sys.executable, "-m", "evertcal", "calibrate", str(data), "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        cwd=cwd,
        text=True,
    ) as proc:
        lines, seen = [], threading.Event()

        def read():
            for line in proc.stderr:
                lines.append(line)
                if marker is None or marker in line:
                    seen.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            if marker is not None:
                assert seen.wait(timeout=600), "".join(lines)
            time.sleep(delay)
            assert proc.poll() is None, "the calibration ended before the interrupt"
            proc.send_signal(signal.SIGINT)
            out_text = proc.stdout.read()
            proc.wait(timeout=300)
        finally:
            proc.kill()
            reader.join(timeout=60)
    return proc.returncode, out_text, "".join(lines)


# (arguments, the stderr line to wait for, seconds after it): the imports and model
# build; nutpie drawing (about 1e5 draws/s here: 1e6 draws take 10 s); PyMC tuning
STAGES = {
    "building": (["--draws", "1000"], None, 2.0),
    "nutpie-drawing": (
        ["--draws", "1000000", "--tune", "200", "--chains", "2"],
        "NUTS[nutpie]",
        1.5,
    ),
    "pymc-tuning": (
        ["--sampler", "pymc", "--tune", "200000", "--draws", "10", "--chains", "1"],
        "NUTS:",
        3.0,
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("stage", list(STAGES))
def test_real_sigint_writes_nothing(short_data, existing, tmp_path, stage):
    extra, marker, delay = STAGES[stage]
    code, out, err = _interrupt(short_data, existing, tmp_path, [*extra, "--json"], marker, delay)
    assert code == 130, err
    assert out == ""
    assert f"interrupted; nothing written; the existing {existing} is untouched" in err
    assert "Traceback" not in err
    assert existing.read_bytes() == GOOD  # the same file, never rewritten: not regenerated
    assert not [p for p in existing.parent.iterdir() if p.suffix == ".tmp"]
