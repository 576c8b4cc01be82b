"""Command line of the fuzzer: ``python tools/fuzz [options]`` (``make fuzz``).

Exit status: 0 without anomalies, 1 with anomalies, 2 on a usage error, 3 if the
harness itself failed (a traceback is printed).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as `python tools/fuzz`: make the package importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    __package__ = "fuzz"

from fuzz.runner import Options, format_report, run, write_json  # noqa: E402

QUICK = dict(strides=3000, reference_sample=150, oracle_sample=400, time_budget=20.0,
             block=60)


def parse(argv: list[str] | None = None) -> Options:
    d = Options()
    ap = argparse.ArgumentParser(prog="python tools/fuzz", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--strides", type=int, default=d.strides,
                    help=f"strides over all cases (default {d.strides})")
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--models", default="",
                    help="comma-separated case names or fnmatch patterns; a name also "
                         "selects its sub-cases (SLIPPER = SLIPPER/*); default: all")
    ap.add_argument("--reference-sample", type=int, default=d.reference_sample,
                    help=f"strides re-run by the scipy references (default {d.reference_sample})")
    ap.add_argument("--oracle-sample", type=int, default=d.oracle_sample,
                    help=f"strides given the sampled flight oracle (default {d.oracle_sample})")
    ap.add_argument("--time-budget", type=float, default=d.time_budget,
                    help=f"seconds for the reference phase (default {d.time_budget:g})")
    ap.add_argument("--reference-timeout", type=float, default=d.reference_timeout,
                    help="seconds per reference stride")
    ap.add_argument("--block", type=int, default=d.block,
                    help="strides per random parameter set")
    ap.add_argument("--workers", type=int, default=d.workers)
    ap.add_argument("--tol", type=float, default=d.tol,
                    help="reference agreement, natural-unit relative measure")
    ap.add_argument("--energy-tol", type=float, default=d.energy_tol)
    ap.add_argument("--json", default=d.json_path, help="anomaly file ('' for none)")
    ap.add_argument("--show", type=int, default=d.show,
                    help="reproducers printed per case and kind")
    ap.add_argument("--max-stored", type=int, default=d.max_stored,
                    help="anomalies kept per case and kind in the JSON file (0: all)")
    ap.add_argument("--quick", action="store_true",
                    help="a small run (a few thousand strides, < 1 min)")
    a = ap.parse_args(argv)
    opts = Options(strides=a.strides, seed=a.seed,
                   models=tuple(m.strip() for m in a.models.split(",") if m.strip()),
                   reference_sample=a.reference_sample, oracle_sample=a.oracle_sample,
                   time_budget=a.time_budget, reference_timeout=a.reference_timeout,
                   block=a.block, workers=a.workers, tol=a.tol, energy_tol=a.energy_tol,
                   json_path=a.json or None, show=a.show, max_stored=a.max_stored)
    if a.quick:
        for k, v in QUICK.items():
            if getattr(opts, k) == getattr(d, k):
                setattr(opts, k, v)
    if opts.strides <= 0 or opts.block <= 0 or opts.workers <= 0:
        ap.error("--strides, --block and --workers must be positive")
    return opts


def main(argv: list[str] | None = None) -> int:
    try:
        opts = parse(argv)
    except SystemExit as e:
        return int(e.code or 0)
    try:
        rep = run(opts)
    except ValueError as e:
        print(f"fuzz: {e}", file=sys.stderr)
        return 2
    print(format_report(rep))
    if opts.json_path:
        write_json(rep, opts.json_path)
    return rep.exit_code


if __name__ == "__main__":
    sys.exit(main())
