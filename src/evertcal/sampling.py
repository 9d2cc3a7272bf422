"""Sampler defaults shared by the library and the command line (imports nothing heavy)."""

__all__ = ["TUNE"]

TUNE = 500
"""Warm-up steps per chain of :func:`evertcal.calib.fit.calibrate` and ``evertcal calibrate``.

Chosen by ESS per second of sampling, measured on the bundled data at 4 x 1000 draws
(seeds 1 and 2, both collapse laws, on 2 cores shared with other work):

======  =====================  ==================  ==============  ===========
tune    leapfrog steps / draw  min bulk ESS / s    max R-hat       divergences
======  =====================  ==================  ==============  ===========
300     15-129 (load law: the  10-45               1.002-1.007     0
        adaptation unfinished
        in one of two runs)
500     15                     20-40 (mean 27)     1.002-1.012     0
1000    15                     15-29 (mean 21)     1.003-1.017     0
======  =====================  ==================  ==============  ===========

From 500 on every draw takes 15 leapfrog steps, and 500 steps sample in 0.69 of the
time of 1000 at no worse ESS, R-hat or divergences; at 300 nutpie's low-rank
adaptation is not always finished and a run can take 8x the steps. Settings that
change the posterior's geometry (a discrepancy term, errors in variables) were not
measured: their diagnostics say when a run wants more (``--tune``).
"""
