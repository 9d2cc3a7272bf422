"""``evertcal.forward`` imports and computes with numpy and scipy alone (the layer contract).

Each check runs in a fresh interpreter, where the heavier packages are made
unimportable by ``sys.modules[name] = None`` before anything else is imported.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from evertcal.forward import (
    deflection_profile,
    load_from_tip_deflection,
    root_stress,
    tip_deflection,
    tip_slope,
)

REPO = Path(__file__).resolve().parents[2]
EPS = np.finfo(np.float64).eps

# pymc, pytensor, arviz and numba, and the other packages of the upper layers
BLOCKED = ("pymc", "pytensor", "arviz", "numba", "nutpie", "xarray", "pandas", "matplotlib", "pint")

R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357
Q_MAX = np.pi * P * R**3 / L
LOADS = [0.05, 0.155, 0.18, Q_MAX * (1 - 1e-9), Q_MAX * (1 - 1e-13)]

CHILD = textwrap.dedent(
    """
    import json, sys
    for name in {blocked!r}:
        sys.modules[name] = None
    import numpy as np
    import evertcal.forward as f
    import evertcal.forward.universal as u
    assert u._numba is None, "the compiled path was picked up"
    q = np.array({loads!r})
    args = {args!r}
    out = {{
        "comer": f.tip_deflection(q, *args).tolist(),
        "eq8": f.tip_deflection(q, *args, law="seed-eq8").tolist(),
        "slope": f.tip_slope(q, *args).tolist(),
        "profile": f.deflection_profile(0.1, q, *args).tolist(),
        "stress": f.root_stress(q, *args[:4]).tolist(),
        "inverse": f.load_from_tip_deflection([0.01, 0.05, 0.2], *args).tolist(),
        "modules": sorted(m for m in {blocked!r} if sys.modules.get(m) is not None),
    }}
    print(json.dumps(out))
    """
)


def _run(code: str, env_extra: dict | None = None, cwd: Path | None = None):
    env = dict(os.environ)
    env.pop("EVERTCAL_NO_NUMBA", None)
    env.update(env_extra or {})
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd or Path.home(),
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def _expected():
    args = (L, P, R, T, E)
    q = np.array(LOADS)
    return {
        "comer": tip_deflection(q, *args),
        "eq8": tip_deflection(q, *args, law="seed-eq8"),
        "slope": tip_slope(q, *args),
        "profile": deflection_profile(0.1, q, *args),
        "stress": root_stress(q, *args[:4]),
        "inverse": load_from_tip_deflection([0.01, 0.05, 0.2], *args),
    }


def test_forward_imports_and_computes_without_the_heavy_packages():
    code = CHILD.format(blocked=BLOCKED, loads=LOADS, args=(L, P, R, T, E))
    out = json.loads(_run(code))
    assert out.pop("modules") == []
    for key, expected in _expected().items():
        # the numba path in this process against the numpy path there: rounding only
        np.testing.assert_allclose(out[key], expected, rtol=8 * EPS, atol=0, err_msg=key)


def test_environment_switch_disables_the_compiled_path():
    code = (
        "import evertcal.forward.universal as u, evertcal.forward as f; "
        "assert u._numba is None; print(repr(float(f.tip_deflection(0.155, 0.357, 10.34e3, "
        "0.0127, 50.8e-6, 227e6))))"
    )
    value = float(_run(code, {"EVERTCAL_NO_NUMBA": "1"}))
    expected = float(tip_deflection(0.155, L, P, R, T, E))
    assert abs(value / expected - 1) <= 8 * EPS


@pytest.mark.slow
def test_importing_the_source_folder_does_not_poison_the_kernel_cache(tmp_path):
    # Regression: numba keys its disk cache by file and pickles the module name into it.
    # Importing forward/ as a top-level ``forward`` (from the repository root, or by doctest
    # collection) used to write entries that made every later ``evertcal.forward`` process
    # fail with "No module named 'forward'". Both processes share one fresh cache here.
    pytest.importorskip("numba")
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    call = "tip_deflection(0.155, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)"
    first = _run(
        f"import sys; sys.path.insert(0, {str(REPO)!r}); import forward; "
        f"assert forward.universal._numba is not None; print(repr(float(forward.{call})))",
        env,
        cwd=REPO,
    )
    second = _run(
        "import evertcal.forward as f; assert f.universal._numba is not None; "
        f"print(repr(float(f.{call})))",
        env,
    )
    assert float(first) == float(second) == float(tip_deflection(0.155, L, P, R, T, E))
