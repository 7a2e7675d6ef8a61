"""``poe-eval``: reproduce the paper's Table I or the ARAP lambda study on the twin (or any dataset).

Examples
--------
::

    poe-eval --config configs/table1.yaml
    poe-eval --config configs/arap_study.yaml arap_study.n_samples=20
    poe-eval --config configs/table1.yaml data.path=my_robot.h5 name=table1-robot
    poe-eval --config configs/table1_seeds.yaml seeds.backend=ray
    poe-eval --config configs/contact_table.yaml          # contact detection / localisation (issue 17)
    poe-eval --config configs/twin_sensitivity.yaml       # Table I over a grid of twin settings
    poe-eval --config configs/beyond.yaml                 # POE-M vs end-to-end vs marker-free POE-M

Bad input (a config or dataset that cannot be used: missing, empty, truncated, another format
version) gives one line on stderr and exit status 2, before any run directory is created. A
finished run whose config, dataset and poe source are unchanged is reused.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from ._logging import setup_logging

logger = logging.getLogger("poe.cli.evaluate")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-eval", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="YAML config (configs/table1.yaml or configs/arap_study.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. data.sim_overrides=[n_samples=200]")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def _error(exc: BaseException) -> int:
    """Print ``exc`` as one line (``poe-eval: error: ...``) and return exit status 2."""
    print("poe-eval: error: " + " ".join(str(exc).split()), file=sys.stderr)
    return 2


#: Experiments with their own config class and command (``python -m <module> --config ...``).
DELEGATED_TASKS = {"contact_table": "poe.experiments.contact_table", "twin_sensitivity": "poe.experiments.sensitivity",
                   "beyond": "poe.experiments.beyond"}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..config import peek_key

    task = peek_key(args.config, "task")
    if task in DELEGATED_TASKS:
        import importlib

        module = importlib.import_module(DELEGATED_TASKS[task])
        return int(module.main(["--config", args.config, *args.overrides,
                                *(["--no-progress"] if args.no_progress else [])]) or 0)
    setup_logging(args.verbose)
    from ..config import load_config
    from ..experiments import EvalConfig, InputError, run

    try:
        cfg = load_config(EvalConfig, args.config, args.overrides)
    except (OSError, ValueError) as exc:
        return _error(exc)
    t0 = time.perf_counter()
    try:
        results, out = run(cfg, progress=not args.no_progress)
    except InputError as exc:
        return _error(exc)
    except KeyboardInterrupt:
        print("poe-eval: interrupted; finished runs and the cached dataset are kept, rerun to resume",
              file=sys.stderr)
        return 130
    print()
    print((out / "table.md").read_text())
    print(f"results in {out}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
