"""slip-envs fuzzer: seeded random strides over every model and mode (``make fuzz``).

Run::

    make fuzz                                  # 1e6 strides, 10k reference strides
    make fuzz FUZZ_ARGS="--quick"              # a few thousand strides
    .venv/bin/python tools/fuzz --models 'SLIPPER*' --strides 200000 --seed 3
    .venv/bin/python tools/fuzz --help

It prints, per model/mode (a *case*), the outcome counts per failure name, the strides
over 10 ms and 50 ms, the anomalies per kind, the independent checks done (reference,
energy, flight oracle) and where in parameter space the anomalies are; then one-line
reproducers (``Model(Params(...)).stride([...], [...])``, full-precision floats). All
anomalies (up to ``--max-stored`` per case and kind) go to ``runs/fuzz/anomalies.json``.
The exit status is 1 if there is any anomaly, 3 if the harness itself failed.

What is checked (``checks`` lists the anomaly kinds): exceptions on valid input; bad
input (NaN, inf, bools, strings, None, complex, wrong shapes, out-of-range actions and
parameters) must raise ValueError; failure names must be in ``FAILURES``; a success
must be finite (state, times, numeric info); no negative times; no zero-length stance
that lifts off; no stride over 50 ms; energy conservation where the stride conserves
it; the first flight against closed-form ballistics (``oracle``); a random sample
against the scipy references of tests/ (``references``).

Adding a model is one :class:`cases.Case` entry in ``cases.CASES``: how to build it
with random parameters, how to draw valid states and actions, and which checks apply.
Entries whose model ``slip_envs.models`` does not export yet are skipped (the
spoked-runner entries until those models land). :func:`runner.run` is the API (the
harness tests, tests/test_fuzz_harness.py, run it on deliberately wrong models).
"""
