"""The guard of tests/conftest.py: a test not marked slow cannot sample, a slow one can."""

import pytest


@pytest.mark.parametrize(
    ("module", "call"),
    [
        ("pymc", lambda m: m.sample()),
        ("pymc", lambda m: m.sample_smc()),
        ("pymc", lambda m: m.fit()),
        ("pymc", lambda m: m.variational.inference.Inference.fit(None)),
        ("nutpie", lambda m: m.sample(None)),
    ],
    ids=["pymc.sample", "pymc.sample_smc", "pymc.fit", "Inference.fit", "nutpie.sample"],
)
def test_a_fast_test_that_samples_fails(module, call):
    import importlib

    # each call would raise at once without a model; the guard stops it before that
    with pytest.raises(pytest.fail.Exception, match="is not marked slow but calls"):
        call(importlib.import_module(module))


@pytest.mark.slow  # marked so that the guard lets the call through; it samples nothing
def test_a_slow_test_reaches_the_sampler():
    import pymc as pm

    # past the guard, PyMC itself refuses: there is no model to sample
    with pytest.raises(TypeError, match="No model on context stack"):
        pm.sample()
