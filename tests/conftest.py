"""Test configuration: make the tests/ helpers (e.g. reference_slip) importable; OpenMP's
idle threads sleep at once (OMP_WAIT_POLICY, before any test module loads torch: what
slip_envs.agents.rl sets in a process where it comes first, see its OMP_WAIT_POLICY)."""
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
