"""evertcal.bench: benchmarks, each measured against a baseline timed in the same run.

Beside the library, not part of it: nothing in ``forward``, ``datasets``, ``calib``
or ``reports`` imports this package. One module per thing measured, each with a
``run(quick=..., progress=...)`` that returns a JSON-ready dict
(``evertcal bench WHAT`` runs it and writes ``bench_WHAT.json``):

- :mod:`~evertcal.bench.forward`: the forward solvers' error against run time,
  the seed's theoretical maxima and the stability checks;
- :mod:`~evertcal.bench.calibrate`: the compiled model against the naive
  baseline of :mod:`~evertcal.bench.naive` (quadrature Ops, finite differences);
  with ``--scale``, :mod:`~evertcal.bench.scale`: cost and convergence against data
  size, 1x, 5x and 20x the bundled tubes (``bench_calibrate_scale.json``);
- :mod:`~evertcal.bench.inference`: NUTS and the approximations against a long
  NUTS reference;
- :mod:`~evertcal.bench.sweep`: design-sweep scaling and memory on dask;
- :mod:`~evertcal.bench.ops`: compile, logp+grad and sampling times of the Op
  layer (``measure()``), cold and warm;
- :mod:`~evertcal.bench.refit`: refits through one compiled model
  (:mod:`evertcal.calib.refit`) against compiling every fit;
- :mod:`~evertcal.bench.heldout`: grouped CV's held-out score with errors in
  variables and the elastica, per specimen x draw, against the plain score.
"""

__all__ = ["NAMES"]

#: The benchmarks, in the order ``make bench`` runs the cheap ones; ``evertcal bench`` offers these.
NAMES = ("forward", "calibrate", "inference", "sweep", "ops", "refit", "heldout")
