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
from .simulate import require_sim_extra

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-simulate-gripper",
                                description="Generate a POE gripper twin dataset (docs/gripper.md).")
    p.add_argument("--config", default="configs/sim/gripper.yaml", help="YAML file of a GripperSimConfig")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--out", default=None, help="output directory (default data/sim/<name>-<hash>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="count", default=0, help="debug logging")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. sim.n_samples=120 gripper.n_fingers=2")
    return p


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
