"""Domain randomisation: a twin whose mechanical parameters are redrawn for every trajectory.

``SimConfig.randomize`` ``{name: [lo, hi]}`` (opt-in; empty: the twin as it is, bit-identical)
names mechanical parameters of the twin, each drawn uniformly in ``[lo, hi]`` once per trajectory
(every sample of a trajectory shares one draw, as a finger keeps its modulus while it moves):

- ``fem.youngs_modulus`` (MPa), ``servo.play`` (mm), ``servo.channel_friction``;
- ``servo.tendon_offsets[k]`` (mm), or ``servo.tendon_offsets`` for every tendon (the ones not
  named keep the config's stated or drawn offsets, :func:`poe.sim.twin.tendon_preload`).

The bounds the transfer experiment uses are the calibration's (:data:`poe.calibrate.parameters.PARAMETERS`,
argued in docs/calibration.md), so the randomised twin spans the family the calibration searches.
The draws come from their own stream, ``SeedSequence([seed, 1, trajectory, RANDOMIZE_KEY])``,
disjoint from :mod:`poe.sim.streams`' keys: every other draw of a trajectory (its moves, the
arm, the encoders, the audio noise, the camera) is the one the same config without
``randomize`` makes. The background recording uses the config's own (unrandomised) values.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

__all__ = ["RANDOMIZABLE", "RANDOMIZE_KEY", "check_randomize", "trajectory_parameters", "trajectory_config"]

#: the stream key of the per-trajectory draws (not one of poe.sim.streams.STREAM_KEYS)
RANDOMIZE_KEY = 41
#: the parameters ``SimConfig.randomize`` may name (``servo.tendon_offsets`` expands to each tendon)
RANDOMIZABLE = ("fem.youngs_modulus", "servo.play", "servo.channel_friction", "servo.tendon_offsets")
_TENDON = re.compile(r"^servo\.tendon_offsets\[(\d+)\]$")


def _expanded(randomize: dict, n_tendons: int) -> list[tuple[str, float, float]]:
    """``(name, lo, hi)`` in a fixed order (sorted names; ``servo.tendon_offsets`` per tendon)."""
    out = []
    for name in sorted(randomize):
        lo, hi = (float(v) for v in randomize[name])
        if name == "servo.tendon_offsets":
            out += [(f"servo.tendon_offsets[{k}]", lo, hi) for k in range(n_tendons)]
        else:
            out.append((name, lo, hi))
    return out


def check_randomize(randomize, n_tendons: int) -> None:
    """Validate ``SimConfig.randomize``: known names, ``[lo, hi]`` finite with lo < hi, no tendon twice."""
    if not isinstance(randomize, dict):
        raise TypeError(f"SimConfig.randomize: expected a mapping {{name: [lo, hi]}}, got {type(randomize).__name__}")
    for name, given in randomize.items():
        m = _TENDON.match(str(name))
        if name not in RANDOMIZABLE and not (m and int(m.group(1)) < n_tendons):
            raise ValueError(f"SimConfig.randomize: unknown parameter {name!r}; expected one of {list(RANDOMIZABLE)} "
                             f"or servo.tendon_offsets[k] (k < {n_tendons})")
        if not isinstance(given, (list, tuple)) or len(given) != 2:
            raise ValueError(f"SimConfig.randomize[{name}]: expected [lo, hi], got {given!r}")
        lo, hi = (float(v) for v in given)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"SimConfig.randomize[{name}]: expected finite lo < hi, got [{lo}, {hi}]")
        if name in ("fem.youngs_modulus",) and lo <= 0:
            raise ValueError(f"SimConfig.randomize[{name}]: expected lo > 0, got {lo}")
        if name in ("servo.play", "servo.channel_friction") and lo < 0:
            raise ValueError(f"SimConfig.randomize[{name}]: expected lo >= 0, got {lo}")
    names = [n for n, _, _ in _expanded(randomize, n_tendons)]
    if len(set(names)) != len(names):
        raise ValueError("SimConfig.randomize: a tendon offset is named twice (servo.tendon_offsets and "
                         "servo.tendon_offsets[k])")


def trajectory_parameters(cfg, trajectory: int) -> dict[str, float]:
    """The parameters ``{name: value}`` drawn for ``trajectory`` of ``cfg`` (empty without ``randomize``).

    A pure function of ``(cfg.seed, trajectory, cfg.randomize)``: uniform in each ``[lo, hi]``, one
    draw per expanded name in sorted order.
    """
    if not cfg.randomize:
        return {}
    spec = _expanded(cfg.randomize, cfg.finger.tendon_count)
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 1, int(trajectory), RANDOMIZE_KEY]))
    u = rng.random(len(spec))
    return {name: float(lo + (hi - lo) * x) for (name, lo, hi), x in zip(spec, u)}


def trajectory_config(cfg, trajectory: int):
    """The fixed twin of ``trajectory``: ``cfg`` with its drawn parameters stated and ``randomize``
    emptied (``cfg`` itself when it randomises nothing)."""
    values = trajectory_parameters(cfg, trajectory)
    if not values:
        return cfg
    from .tendons import tendon_preload

    fem, servo = dataclasses.asdict(cfg.fem), dataclasses.asdict(cfg.servo)
    offsets = [float(v) for v in tendon_preload(cfg)]
    for name, v in values.items():
        m = _TENDON.match(name)
        if m:
            offsets[int(m.group(1))] = v
            servo["tendon_offsets"] = tuple(offsets)
        elif name.startswith("fem."):
            fem[name[4:]] = v
        else:
            servo[name[6:]] = v
    return dataclasses.replace(cfg, fem=type(cfg.fem)(**fem), servo=type(cfg.servo)(**servo), randomize={})
