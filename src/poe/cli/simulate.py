"""``poe-simulate``: generate a twin dataset in format v1.

Examples
--------
poe-simulate --config configs/sim/default.yaml
poe-simulate --config configs/sim/tiny.yaml n_samples=30 seed=3 --workers 2 --out /tmp/tiny.h5
poe-simulate --config configs/sim/paper.yaml --backend ray
poe-simulate --config configs/sim/robot_a.yaml --protocol repeatability --poses 5 --clips 10 --out rep.h5
"""

from __future__ import annotations

import argparse
import sys

from ._errors import load_cli_config
from ._logging import setup_logging

__all__ = ["main", "build_parser", "require_sim_extra", "add_simulation_arguments"]


def add_simulation_arguments(p: argparse.ArgumentParser, *, config: str, config_kind: str,
                             workers_default: int | None, workers_help: str, out_help: str,
                             overrides_example: str) -> argparse.ArgumentParser:
    """The options every simulation command shares (``poe-simulate``, ``poe-simulate-gripper``)."""
    p.add_argument("--config", default=config, help=f"YAML file of a {config_kind}")
    p.add_argument("--workers", type=int, default=workers_default, help=workers_help)
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="local process pool or Ray tasks (pip install 'poe[ray]')")
    p.add_argument("--out", default=None, help=out_help)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="count", default=0, help="debug logging")
    p.add_argument("overrides", nargs="*", help=f"dotted overrides, e.g. {overrides_example}")
    return p


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-simulate", description="Generate a POE digital-twin dataset (format v1).")
    add_simulation_arguments(
        p, config="configs/sim/default.yaml", config_kind="SimConfig", workers_default=None,
        workers_help="worker processes (default: all CPUs)",
        out_help="output .h5 (default data/sim/<name>-<hash>.h5)",
        overrides_example="n_samples=200 fem.youngs_modulus=0.4")
    p.add_argument("--protocol", choices=("trajectories", "repeatability"), default="trajectories",
                   help="repeatability: N clips at M fixed poses, torque off and room silence (docs/calibration.md)")
    p.add_argument("--poses", type=int, default=5, help="repeatability protocol: fixed poses (M)")
    p.add_argument("--clips", type=int, default=10, help="repeatability protocol: clips per pose and condition (N)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    from ..sim import SimConfig, simulate

    cfg = load_cli_config("poe-simulate", SimConfig, args.config, args.overrides)
    if cfg is None:
        return 2
    try:
        require_sim_extra()
        if args.protocol == "repeatability":
            from pathlib import Path

            from ..sim.repeatability import simulate_repeatability

            out = args.out or f"data/sim/{cfg.name}-repeatability.h5"
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            print(simulate_repeatability(cfg, out, n_poses=args.poses, n_clips=args.clips, overwrite=True))
            return 0
        path = simulate(cfg, out_path=args.out, workers=args.workers, progress=not args.no_progress,
                        backend=args.backend)
    except ImportError as exc:  # an optional package of the [sim] (or [ray]) extra: one line, no traceback
        print(f"poe-simulate: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # e.g. --poses 1
        print(f"poe-simulate: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


#: The packages of the ``[sim]`` extra the twin imports (lazily), with what for.
SIM_PACKAGES = (("gmsh", "meshing the finger volume (FEM)"), ("open3d", "the virtual camera of the twin"))


def require_sim_extra() -> None:
    """ImportError (one line naming ``pip install 'poe[sim]'``) unless the twin's optional packages import."""
    from .._optional import require_package

    for module, purpose in SIM_PACKAGES:
        require_package(module, extra="sim", purpose=purpose)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
