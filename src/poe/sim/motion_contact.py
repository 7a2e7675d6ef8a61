"""Contact episodes along a moving-twin stream: the arm's probe pressing the finger during holds.

Opt-in (:class:`StreamContactConfig`, ``episode_probability = 0`` by default: no arm, the stream is
bit-identical to one made without this module). The episodes are the static twin's
(:func:`poe.sim.trajectories.sample_episode`: direction, aim height, travel, sweep, sphere or capsule;
:class:`poe.sim.arm.ArmRunner`: first touch on the live shape, force-limited compliant push;
:mod:`poe.sim.contact`: frictionless penalty contact), placed in time:

- an episode occupies one whole hold of the servo plan (the servo goals are constant, as in the
  static twin, where "during an episode the servo goals are held at the waypoint"), so the servo
  timeline and every draw of the ``trajectory`` and ``encoder`` streams are the same with and
  without contact; which holds get an episode, and each episode's content, come from the ``arm``
  stream. Holds shorter than ``min_hold_s`` get none;
- within the hold of length ``H``, with ``u = (t - start) / H``: push from the first touch to the
  full travel for ``u`` in [0, 0.5), then the sideways sweep (or, without one, a dwell at full
  travel) for [0.5, 0.75), then a retract back to the first-touch point for [0.75, 1]; the arm
  moves linearly in time in each phase (the ``ArmRunner`` sub-steps a solve by ``max_substep``);
- quasi-static at the motion's FEM solves (``fem_rate``), like the servo moves: the arm's speed
  (e.g. 25 mm in 0.4 s) is far below what excites the finger's dynamics; between solves the
  vertices and the contact depth are interpolated linearly, so the onset of a touch is spread
  over one solve interval (40 ms by default);
- the audio: each overlap-add frame's response has the static twin's contact damping at the
  first-touch point with the interpolated depth (:meth:`poe.sim.acoustics.AcousticModel.transfer`);
- labels per FEM solve (stored with the stream, data/README.md "Stream files"): ``contact`` (force >
  0), ``contact_point`` (first-touch point, NaN without contact), ``contact_depth`` (travel past the
  first touch, mm), ``contact_force`` (N), ``penetration`` (mm) and the episodes' start / end times.

Not modelled in streams: the probe's occlusion of the camera (the clouds and markers of a stream
are rendered without the arm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.stream import StreamContact
from ..validation import check_float
from .config import SimConfig
from .trajectories import ArmEpisode, Step, sample_episode

__all__ = ["StreamContactConfig", "plan_contact_episodes", "episode_step", "contact_at",
           "simulate_contact_motion"]

PUSH_END, SWEEP_END = 0.5, 0.75   # fractions of the hold (module doc)


@dataclass
class StreamContactConfig:
    """Contact episodes of a moving-twin stream (module doc); the episodes' content is the static
    twin's ``SimConfig.contact``.

    Attributes
    ----------
    episode_probability : float
        Chance that a hold of at least ``min_hold_s`` becomes a contact episode (0: none, the default).
    min_hold_s : float
        Shortest hold that can hold an episode (s).
    """

    episode_probability: float = 0.0
    min_hold_s: float = 0.3

    def __post_init__(self) -> None:
        check_float("StreamContactConfig.episode_probability", self.episode_probability, strict=False, maximum=1.0)
        check_float("StreamContactConfig.min_hold_s", self.min_hold_s, strict=False)

    @property
    def enabled(self) -> bool:
        return self.episode_probability > 0


def plan_contact_episodes(cfg: SimConfig, contact: StreamContactConfig, holds, rng: np.random.Generator) -> list:
    """``(start, end, ArmEpisode)`` for the holds (list of ``(start, end)`` s) that become episodes;
    every hold long enough draws one number from ``rng`` (the ``arm`` stream), an episode draws its
    content after it."""
    out = []
    for start, end in holds:
        if end - start < contact.min_hold_s:
            continue
        if rng.random() < contact.episode_probability:
            out.append((float(start), float(end), sample_episode(cfg, rng)))
    return out


def episode_step(goal_ticks, episode: ArmEpisode, start: float, end: float, t: float) -> Step:
    """The arm's commanded :class:`Step` at time ``t`` in the episode held over [start, end]."""
    u = float(np.clip((t - start) / max(end - start, 1e-9), 0.0, 1.0))
    swept = bool(np.any(episode.sweep != 0))
    if u < PUSH_END:
        return Step(goal_ticks=goal_ticks, episode=episode, travel_fraction=u / PUSH_END, phase="push", time=t)
    if u < SWEEP_END:
        if not swept:
            return Step(goal_ticks=goal_ticks, episode=episode, travel_fraction=1.0, phase="push", time=t)
        return Step(goal_ticks=goal_ticks, episode=episode, travel_fraction=1.0, phase="sweep", time=t,
                    sweep_fraction=(u - PUSH_END) / (SWEEP_END - PUSH_END))
    return Step(goal_ticks=goal_ticks, episode=episode, travel_fraction=1.0 - (u - SWEEP_END) / (1.0 - SWEEP_END),
                sweep_fraction=1.0 if swept else 0.0, phase="retract", time=t)


def contact_at(track, t) -> tuple[np.ndarray, np.ndarray]:
    """Contact point (k, 3) (NaN without contact) and depth (k,) mm at times ``t`` (k,) of a
    :class:`~poe.sim.motion.MotionTrack` with contact labels: the depth linear between solves, the
    point that of whichever neighbouring solve is in contact (one episode has one first touch)."""
    c = track.contact
    i0, i1, a = track._weights(t)
    d = c.contact_depth.astype(np.float64)
    depth = np.where(a == 0, d[i0], (1 - a) * d[i0] + a * d[i1])
    pts = c.contact_point.astype(np.float64)
    point = np.where(c.contact[i0][:, None], pts[i0], pts[i1])
    on = (depth > 0) & np.all(np.isfinite(point), axis=1)
    return np.where(on[:, None], point, np.nan), np.where(on, depth, 0.0)


def _active(episodes: list, t: float):
    for j, (start, end, ep) in enumerate(episodes):
        if start <= t <= end:
            return j
    return None


def simulate_contact_motion(twin, contact: StreamContactConfig, rngs: dict, goals, holds, solve_at, times) -> dict:
    """The solves of :func:`poe.sim.motion.simulate_motion` with the arm's episodes (module doc): the
    same solves and the same ``encoder`` draws (one per solve) as without contact (the arm's
    sub-steps draw their discarded encoder noise from a scratch generator). Returns the
    :class:`~poe.sim.motion.MotionTrack` fields ``vertices``, ``tensions``, ``servo_positions`` and
    ``contact`` (a :class:`poe.data.stream.StreamContact`)."""
    from .arm import ArmRunner

    episodes = plan_contact_episodes(twin.config, contact, holds, rngs["arm"])
    arm, scratch = ArmRunner(twin), np.random.default_rng(0)
    twin.reset()
    V, T, P = [], [], []
    labels = {"contact": [], "contact_point": [], "contact_depth": [], "contact_force": [], "penetration": []}
    current, touched = None, []
    for k in solve_at:
        t = float(times[k])
        j = _active(episodes, t)
        if j is not None and j != current:            # a new episode: find the first touch on the live shape
            current = j
            if arm.begin(episodes[j][2]):
                touched.append(j)
            else:
                arm.reset()
        if j is None or arm.episode is None:
            arm.reset()
            current = j
            state, cp, depth = twin.step(goals[k], rngs["encoder"]), None, 0.0
            readings = state.servo_positions
        else:
            start, end, ep = episodes[j]
            state, depth = arm.step(episode_step(goals[k], ep, start, end, t), scratch)
            cp = arm.contact_point
            goal = np.round(np.asarray(goals[k], dtype=float))
            readings = twin.servo.encoder_readings(goal, twin.tensions, rngs["encoder"])
        touching = state.contact_force > 0
        V.append(state.surface.astype(np.float32))
        T.append(state.tensions.astype(np.float32))
        P.append(readings)
        labels["contact"].append(touching)
        labels["contact_point"].append(cp if touching else np.full(3, np.nan))
        labels["contact_depth"].append(depth if touching else 0.0)
        labels["contact_force"].append(state.contact_force)
        labels["penetration"].append(state.penetration)
    ct = StreamContact(contact=np.asarray(labels["contact"], bool),
                      contact_point=np.asarray(labels["contact_point"], np.float32).reshape(-1, 3),
                      contact_depth=np.asarray(labels["contact_depth"], np.float32),
                      contact_force=np.asarray(labels["contact_force"], np.float32),
                      penetration=np.asarray(labels["penetration"], np.float32),
                      episode_start=np.array([episodes[j][0] for j in touched], np.float64),
                      episode_end=np.array([episodes[j][1] for j in touched], np.float64))
    return {"vertices": np.asarray(V), "tensions": np.asarray(T), "servo_positions": np.asarray(P).astype(np.int32),
            "contact": ct}
