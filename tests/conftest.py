"""Test configuration: make the tests/ helpers (e.g. reference_slip) importable."""
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
