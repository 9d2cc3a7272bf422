"""The ``sbc`` command: its files and verdict, its client options and its flag errors.

The replications are faked (``sbc.run`` is replaced), so nothing samples here.
"""

import json

import pytest

from evertcal import cli
from evertcal.calib import cluster, sbc
from evertcal.cli import sbc as sbc_cmd


def test_cli_writes_json_figure_and_page(tmp_path, monkeypatch, capsys, fake_sbc_results):
    design = sbc.Design()
    fake = sbc.summarize(
        design, fake_sbc_results(design, lambda rng, q: rng.integers(0, 100)), sbc.Sampler(), 0.01
    )
    fake["wall_s"] = 12.0
    calls = []
    client = object()

    def run(d, reps, **kw):
        calls.append((d.collapse_law, reps, kw["sampler"], kw["client"] is client))
        return fake

    def make_client(scheduler=None, workers=None):
        calls.append(("client", scheduler, workers))
        return client

    monkeypatch.setattr(sbc, "run", run)
    monkeypatch.setattr(cluster, "make_client", make_client)
    monkeypatch.setattr(cluster, "close_client", lambda c: calls.append("closed"))
    code = cli.main(
        ["sbc", "--law", "load", "--reps", "24", "--workers", "2", "--out", str(tmp_path)]
    )
    assert code == 0
    # --workers 2: a local cluster, made once for every law, closed at the end
    assert calls == [
        ("client", None, 2),
        ("load", 24, sbc.Sampler(500, 1000, 2), True),
        "closed",
    ]
    data = json.loads((tmp_path / "sbc_load.json").read_text())
    assert data["ranks"] == fake["ranks"]
    assert (tmp_path / "sbc_load_ecdf.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (tmp_path / "sbc.html").read_text()
    assert "collapse_factor[LDPE, straight]" in page and "sbc_load_ecdf.png" in page
    assert "PASSED" in capsys.readouterr().out
    # a failed check is exit status 1
    fake["passed"] = False
    assert cli.main(["sbc", "--law", "load", "--out", str(tmp_path)]) == 1


def test_cli_runs_in_process_by_default_and_passes_the_scheduler(
    tmp_path, monkeypatch, capsys, fake_sbc_results
):
    design = sbc.Design()
    fake = sbc.summarize(
        design, fake_sbc_results(design, lambda rng, q: rng.integers(0, 100)), sbc.Sampler(), 0.01
    )
    seen, made = [], []
    monkeypatch.setattr(sbc, "run", lambda d, reps, **kw: seen.append(kw["client"]) or fake)
    monkeypatch.setattr(
        cluster, "make_client", lambda scheduler=None, workers=None: made.append(scheduler) or "c"
    )
    monkeypatch.setattr(cluster, "close_client", lambda c: made.append(("closed", c)))
    out = ["--law", "load", "--out", str(tmp_path)]
    assert cli.main(["sbc", *out]) == 0
    assert cli.main(["sbc", *out, "--workers", "1"]) == 0
    assert seen == [None, None] and made == []  # no cluster unless asked for
    assert cli.main(["sbc", "--law", "both", *out[2:], "--scheduler", "tcp://10.1.2.3:8786"]) == 0
    assert seen[2:] == ["c", "c"]  # both laws on the one client
    assert made == ["tcp://10.1.2.3:8786", ("closed", "c")]
    capsys.readouterr()
    monkeypatch.undo()  # the real make_client refuses workers with a scheduler
    assert cli.main(["sbc", *out, "--scheduler", "tcp://h:8786", "--workers", "2"]) == 2
    assert "applies to a local cluster only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["sbc", *out, "--workers", "0"])


def test_cli_full_flag_and_unit_errors(tmp_path, monkeypatch, capsys, fake_sbc_results):
    seen = []

    def run(d, reps, **kw):
        seen.append((d, reps, kw["sampler"]))
        return sbc.summarize(
            d, fake_sbc_results(d, lambda rng, q: rng.integers(0, 100)), kw["sampler"], 0.01
        )

    monkeypatch.setattr(sbc, "run", run)
    args = ["sbc", "--law", "displacement", "--full", "--tensile-modulus", "227MPa"]
    assert cli.main([*args, "--out", str(tmp_path)]) == 0
    design, reps, sampler = seen[0]
    assert reps == sbc_cmd.FULL["reps"]
    assert (sampler.draws, sampler.tune) == (sbc_cmd.FULL["draws"], sbc_cmd.FULL["tune"])
    assert design.tensile_modulus == pytest.approx(227e6)
    assert design.collapse_law == "displacement"
    assert (tmp_path / "sbc_displacement_ecdf.png").exists()
    with pytest.raises(SystemExit):
        cli.main(["sbc", "--tensile-modulus", "227mm"])
    assert "--tensile-modulus" in capsys.readouterr().err
