"""Entry point kept at the top of the repository: ``python train.py ...``.

The trainer lives in the package (:mod:`slip_envs.agents.train`); after any install the
same command line is also ``slip-envs-train ...`` or ``python -m slip_envs.agents.train``.
"""
import sys

from slip_envs.agents.train import main

if __name__ == "__main__":
    sys.exit(main())
