"""``poe-calibrate``: fit the twin to a format-v1 recording; writes a calibrated SimConfig YAML.

Examples
--------
::

    poe-calibrate --config configs/calibrate.yaml --data recording.h5
    poe-calibrate --config configs/calibrate.yaml --data data/sim/robot_a.h5 --out runs/calib_a max_samples=100

Writes ``<out>/<name>.yaml`` (the calibrated twin: ``poe-simulate --config`` it), ``results.json``,
``report.md`` and figures (docs/calibration.md). Exit status 0 done; 2 a bad config, a missing or
unreadable recording, or a recording without a contact-free sample (one line).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._errors import fail, load_cli_config
from ._logging import setup_logging

__all__ = ["main", "build_parser"]

PROG = "poe-calibrate"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--config", required=True, help="YAML of a CalibrateConfig (configs/calibrate.yaml)")
    p.add_argument("--data", required=True, help="the recording: a format-v1 .h5 file")
    p.add_argument("--repeatability", default=None,
                   help="a repeatability recording for the noise model (same as repeatability=PATH)")
    p.add_argument("--out", default=None, help="output directory (default runs/calibrate-<recording stem>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="count", default=0, help="debug logging")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. max_samples=100 optimiser.max_nfev=20")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    from ..calibrate import CalibrateConfig, calibrate

    cfg = load_cli_config(PROG, CalibrateConfig, args.config, args.overrides)
    if cfg is None:
        return 2
    if args.repeatability:
        cfg.repeatability = args.repeatability
    data = Path(args.data)
    if cfg.repeatability and not Path(cfg.repeatability).is_file():
        return fail(PROG, f"repeatability recording not found: {cfg.repeatability}")
    if not data.is_file():
        return fail(PROG, f"recording not found: {data}")
    if not Path(cfg.base).is_file():
        return fail(PROG, f"base twin config not found: {cfg.base}")
    out = Path(args.out) if args.out else Path("runs") / f"calibrate-{data.stem}"
    try:
        res = calibrate(cfg, data, out, progress=not args.no_progress)
    except (OSError, ValueError) as exc:
        return fail(PROG, exc)
    r = res["residuals"]
    print(f"{PROG}: marker RMS {r['before']['marker_rms_mm']:.3f} -> {r['after']['marker_rms_mm']:.3f} mm, "
          f"cloud-to-surface {r['before']['cloud_to_surface_mm']:.3f} -> {r['after']['cloud_to_surface_mm']:.3f} mm; "
          f"wrote {out / res['calibrated_config']} and {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
