"""The twin's parameters that a lab cannot measure directly, with their physical bounds.

Each :class:`Parameter` names a field of :class:`poe.sim.SimConfig` (dotted, with ``[k]`` for one
entry of a per-tendon / per-microphone tuple), its unit, its bounds and its stage: ``"mechanics"``
(needs FEM solves, fitted by :mod:`poe.calibrate.mechanics`) or ``"acoustics"`` (no FEM: those
``linear`` in dB fitted in closed form by :mod:`poe.calibrate.acoustics`, the others by bounded
least squares at the simulated shapes, :mod:`poe.calibrate.acoustic_fit`). The bounds are argued in
docs/calibration.md ("Parameters and bounds").
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np

from ..sim.config import SimConfig
from ..sim.twin import tendon_preload

__all__ = ["Parameter", "PARAMETERS", "resolve_parameters", "apply_parameters", "parameter_values",
           "randomization_ranges"]


@dataclass(frozen=True)
class Parameter:
    """One calibrated quantity: ``path`` in the SimConfig, ``bounds`` (lo, hi) in ``unit``.

    ``hard`` is the physically possible range (bounds a config chooses must lie inside it).
    """

    name: str
    path: str
    unit: str
    bounds: tuple[float, float]
    hard: tuple[float, float]
    stage: str = "mechanics"
    linear: bool = False           # acoustics: linear in dB (closed form), else bounded least squares

    @property
    def span(self) -> float:
        return float(self.bounds[1] - self.bounds[0])


def _tendons(n: int = 4) -> dict[str, Parameter]:
    return {f"servo.tendon_offsets[{k}]": Parameter(f"servo.tendon_offsets[{k}]", f"servo.tendon_offsets[{k}]", "mm",
                                                   (-1.5, 0.5), (-5.0, 5.0)) for k in range(n)}


def _mics(n: int = 6) -> dict[str, Parameter]:
    return {f"acoustics.mic_height_offset[{k}]": Parameter(f"acoustics.mic_height_offset[{k}]",
                                                          f"acoustics.mic_height_offset[{k}]", "mm", (-5.0, 5.0),
                                                          (-15.0, 15.0), stage="acoustics") for k in range(n)}


#: name -> Parameter: the default bounds (docs/calibration.md argues each)
PARAMETERS: dict[str, Parameter] = {
    "fem.youngs_modulus": Parameter("fem.youngs_modulus", "fem.youngs_modulus", "MPa", (0.30, 0.80), (1e-3, 50.0)),
    "servo.play": Parameter("servo.play", "servo.play", "mm", (0.2, 1.6), (0.0, 10.0)),
    "servo.channel_friction": Parameter("servo.channel_friction", "servo.channel_friction", "-", (0.05, 0.6),
                                        (0.0, 2.0)),
    **_tendons(),
    # acoustics, linear in dB: fitted in closed form, the bounds only clip and flag
    "acoustics.mic_gain_db": Parameter("acoustics.mic_gain_db", "acoustics.mic_gain_db", "dB", (-10.0, 10.0),
                                       (-40.0, 40.0), stage="acoustics", linear=True),
    "acoustics.mic_ripple_db": Parameter("acoustics.mic_ripple_db", "acoustics.mic_ripple_db", "dB", (-4.0, 4.0),
                                         (-20.0, 20.0), stage="acoustics", linear=True),
    "acoustics.speaker_response_db": Parameter("acoustics.speaker_response_db", "acoustics.speaker_response_db", "dB",
                                               (-6.0, 6.0), (-30.0, 30.0), stage="acoustics", linear=True),
    # acoustics, nonlinear: bounded least squares at the simulated shapes, no FEM (poe.calibrate.acoustic_fit)
    **_mics(),
    "acoustics.duct_loss": Parameter("acoustics.duct_loss", "acoustics.duct_loss", "x Kirchhoff", (0.7, 4.0),
                                     (0.0, 20.0), stage="acoustics"),
    "acoustics.wall_loss": Parameter("acoustics.wall_loss", "acoustics.wall_loss", "1/mm", (0.02, 0.25), (0.0, 2.0),
                                     stage="acoustics"),
    "acoustics.structure_level": Parameter("acoustics.structure_level", "acoustics.structure_level", "-", (0.05, 0.8),
                                           (0.0, 5.0), stage="acoustics"),
    "acoustics.temperature": Parameter("acoustics.temperature", "acoustics.temperature", "deg C", (15.0, 32.0),
                                       (-20.0, 60.0), stage="acoustics"),
}

#: names that expand to one parameter per entry (``name[k]``)
_EXPANDED = ("servo.tendon_offsets", "acoustics.mic_height_offset")

_INDEXED = re.compile(r"^(?P<base>[a-z_.]+)\[(?P<k>\d+)\]$")


def resolve_parameters(names, bounds: dict | None = None) -> list[Parameter]:
    """The :class:`Parameter` of each name in ``names`` with ``bounds`` overrides ``{name: [lo, hi]}``.

    ``"servo.tendon_offsets"`` expands to its four tendons, ``"acoustics.mic_height_offset"`` to its
    six mics. Raises ValueError on an unknown name, a duplicate, bounds that are not ``lo < hi`` or
    that leave the parameter's physical range.
    """
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise TypeError(f"parameters: expected a list of names, got {names!r}")
    expanded: list[str] = []
    for n in names:
        expanded += [k for k in PARAMETERS if k.startswith(n + "[")] if n in _EXPANDED else [n]
    unknown = [n for n in expanded if n not in PARAMETERS]
    if unknown:
        raise ValueError(f"unknown calibration parameter(s) {unknown}; known: {', '.join(PARAMETERS)}")
    if len(set(expanded)) != len(expanded):
        raise ValueError(f"parameters: duplicate names in {expanded}")
    bounds = dict(bounds or {})
    extra = [k for k in bounds if not any(k == n or n.startswith(k + "[") for n in expanded)]
    if extra:
        raise ValueError(f"bounds given for parameter(s) not calibrated: {extra}")
    out = []
    for n in expanded:
        p = PARAMETERS[n]
        given = bounds.get(n, bounds.get(n.split("[")[0]))
        if given is not None:
            lo, hi = _check_bounds(n, given, p.hard)
            p = dataclasses.replace(p, bounds=(lo, hi))
        out.append(p)
    return out


def _check_bounds(name: str, given, hard: tuple[float, float]) -> tuple[float, float]:
    if not isinstance(given, (list, tuple)) or len(given) != 2:
        raise ValueError(f"bounds of {name}: expected [lo, hi], got {given!r}")
    lo, hi = (float(v) for v in given)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"bounds of {name}: expected finite lo < hi, got [{lo}, {hi}]")
    if lo < hard[0] or hi > hard[1]:
        raise ValueError(f"bounds of {name}: [{lo}, {hi}] leave the physical range [{hard[0]}, {hard[1]}]")
    return lo, hi


def _get(cfg: SimConfig, path: str):
    m = _INDEXED.match(path)
    base = m.group("base") if m else path
    obj = cfg
    for part in base.split("."):
        obj = getattr(obj, part)
    return obj, (int(m.group("k")) if m else None)


def parameter_values(cfg: SimConfig, params: list[Parameter]) -> np.ndarray:
    """Current values (p,) of the mechanical ``params`` in ``cfg`` (tendon offsets: stated or drawn)."""
    drawn = tendon_preload(cfg)
    out = []
    for p in params:
        value, k = _get(cfg, p.path)
        if p.path.startswith("servo.tendon_offsets"):
            value = drawn[k]
        out.append(float(value))
    return np.asarray(out)


def apply_parameters(cfg: SimConfig, params: list[Parameter], values) -> SimConfig:
    """A copy of ``cfg`` with the mechanical ``params`` set to ``values`` (p,)."""
    values = np.asarray(values, dtype=float)
    if values.shape != (len(params),):
        raise ValueError(f"values: expected shape ({len(params)},), got {values.shape}")
    fem, servo = dataclasses.asdict(cfg.fem), dataclasses.asdict(cfg.servo)
    offsets = list(tendon_preload(cfg))
    for p, v in zip(params, values):
        section, _, rest = p.path.partition(".")
        if rest.startswith("tendon_offsets"):
            offsets[int(rest[rest.index("[") + 1:-1])] = float(v)
            servo["tendon_offsets"] = tuple(offsets)
        elif section == "fem":
            fem[rest] = float(v)
        elif section == "servo":
            servo[rest] = float(v)
        else:
            raise ValueError(f"apply_parameters: {p.name} is not a mechanical parameter")
    return dataclasses.replace(cfg, fem=type(cfg.fem)(**fem), servo=type(cfg.servo)(**servo))


def randomization_ranges(names=("fem.youngs_modulus", "servo.tendon_offsets", "servo.play", "servo.channel_friction"),
                         bounds: dict | None = None) -> dict[str, list[float]]:
    """``SimConfig.randomize`` over the calibration bounds of the mechanical ``names``:
    ``{name: [lo, hi]}`` (tendons one by one), the domain-randomised twin of docs/calibration.md."""
    params = resolve_parameters(list(names), bounds)
    acoustic = [p.name for p in params if p.stage != "mechanics"]
    if acoustic:
        raise ValueError(f"randomization_ranges: only mechanical parameters are randomised, got {acoustic}")
    return {p.path: [float(p.bounds[0]), float(p.bounds[1])] for p in params}
