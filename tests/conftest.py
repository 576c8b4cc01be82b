"""Test configuration: make the tests/ helpers (e.g. reference_slip) importable; OpenMP's
idle threads sleep at once (OMP_WAIT_POLICY, before any test module loads torch: what
slip_envs.agents.rl sets in a process where it comes first, see its OMP_WAIT_POLICY);
tests that drive SB3 directly log into pytest's temporary directory (SB3_LOGDIR), not
into a new tempdir/SB3-<time> folder each."""
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _sb3_logdir(tmp_path_factory):
    os.environ.setdefault("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3")))
    yield
