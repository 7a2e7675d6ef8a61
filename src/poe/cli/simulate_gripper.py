"""``poe-simulate-gripper``: generate a gripper dataset (a directory of per-finger format-v1 files).

Examples
--------
poe-simulate-gripper --config configs/sim/gripper.yaml
poe-simulate-gripper --config configs/sim/gripper_tiny.yaml gripper.n_fingers=2 --out /tmp/grip --workers 2
"""

from __future__ import annotations

import argparse
import sys

from ._errors import fail, load_cli_config
from ._logging import setup_logging
from .simulate import add_simulation_arguments, require_sim_extra

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-simulate-gripper",
                                description="Generate a POE gripper twin dataset (docs/gripper.md).")
    return add_simulation_arguments(
        p, config="configs/sim/gripper.yaml", config_kind="GripperSimConfig", workers_default=1,
        workers_help="worker processes (default 1)",
        out_help="output directory (default data/sim/<name>-<hash>)",
        overrides_example="sim.n_samples=120 gripper.n_fingers=2")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    from ..config import config_hash
    from ..sim.gripper import GripperSimConfig
    from ..sim.gripper_generate import simulate_gripper

    cfg = load_cli_config("poe-simulate-gripper", GripperSimConfig, args.config, args.overrides)
    if cfg is None:
        return 2
    out = args.out or f"data/sim/{cfg.name}-{config_hash(cfg)}"
    try:
        require_sim_extra()
        path = simulate_gripper(cfg, out, workers=args.workers, backend=args.backend, progress=not args.no_progress)
    except (ImportError, OSError) as exc:
        return fail("poe-simulate-gripper", exc)
    print(path)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
