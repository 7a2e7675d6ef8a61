"""Cross-talk levels of the gripper twin: one neighbour's speaker at finger 0's microphones, re its own.

Bent states of tests/gripper/test_crosstalk.py, white drives, nuisances off; all paths, the
airborne path alone and the palm path alone (docs/gripper.md, "Levels").

    PYTHONPATH=src python benchmarks/gripper_crosstalk_levels.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "gripper"))
from test_crosstalk import _rngs, _states  # noqa: E402

from poe.sim.crosstalk import CrossTalkConfig  # noqa: E402
from poe.sim.gripper import GripperSimConfig, GripperTwin, gripper_record  # noqa: E402


def main() -> None:
    tw = GripperTwin(GripperSimConfig())
    st = _states(tw)
    n, L = 4000, tw.acoustics[0].config.ir_length
    D = np.random.default_rng(5).standard_normal((3, n + L)) * 0.05
    for name, ct in [("both", CrossTalkConfig()), ("airborne", CrossTalkConfig(structure_level=0)),
                     ("palm", CrossTalkConfig(airborne_level=0))]:
        parts = [gripper_record(tw, st, n, _rngs(tw), nuisances=False, drive=D * (np.arange(3) == k)[:, None],
                                crosstalk=ct)[0] for k in range(3)]
        own, other = parts[0][0].std(axis=1), parts[1][0].std(axis=1)
        print(f"{name:9s} neighbour re own per mic (dB):", np.round(20 * np.log10(other / own), 1))


if __name__ == "__main__":
    main()
