"""slip-envs fuzzer (``make fuzz``): seeded random strides over every model and mode.

``python tools/fuzz --help`` for the command line; :func:`runner.run` for the API
(the harness tests, tests/test_fuzz_harness.py, call it with their own cases).
"""
