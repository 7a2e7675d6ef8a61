"""The moving twin: the finger's shape sampled in time along servo moves with the servo's profile.

Where the static twin (:mod:`poe.sim.trajectories`) holds the finger still for every 0.25 s clip,
a *motion* runs the two servos continuously between random waypoints, each servo on its own
trapezoidal velocity profile (Dynamixel "Profile Velocity" / "Profile Acceleration": the
collector's settings, ``poe.hardware.ServoConfig.profile_velocity = 100`` x 0.229 rev/min =
137.4 deg/s and ``profile_acceleration = 20`` x 214.577 rev/min^2 = 429.2 deg/s^2,
:class:`MotionConfig`), with a hold of random length at every waypoint.

**Quasi-static per frame.** The body is solved quasi-statically (:meth:`poe.sim.twin.FingerTwin.step`,
the same FEM, tendons, play and capstan friction as the static twin) at ``fem_rate`` Hz, each solve
warm-started from the previous one; the shapes are stored at ``frame_rate`` Hz by linear
interpolation of the vertex positions between consecutive solves. No inertia or viscoelasticity:
at the profile's speeds (a full 170 deg move takes ~1.5 s) the finger's first bending mode
(tens of Hz for a 110 mm silicone finger) is far above the motion's frequencies, which is what
justifies the quasi-static assumption; its ringing is not modelled. Linear interpolation of
vertices over 1 / ``fem_rate`` (40 ms by default, at most ~0.8 mm of tendon pull-in at the cruise
speed) is the one approximation added by the time sampling (docs/moving_twin.md).

Contact episodes (the arm's probe pressing during holds) are opt-in: :mod:`poe.sim.motion_contact`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..validation import check_float, check_range
from .config import SimConfig
from .servo import mm_to_ticks
from .twin import FingerTwin

logger = logging.getLogger(__name__)

__all__ = ["MotionConfig", "MotionTrack", "trapezoid_profile", "plan_servo_motion", "plan_servo_holds",
           "simulate_motion"]

_DEG_PER_S_PER_PROFILE_UNIT = 0.229 * 360.0 / 60.0        # Dynamixel X: 0.229 rev/min per unit
_DEG_PER_S2_PER_ACCEL_UNIT = 214.577 * 360.0 / 3600.0     # Dynamixel X: 214.577 rev/min^2 per unit


@dataclass
class MotionConfig:
    """How a moving-twin stream is sampled in time (all times in s, rates in Hz).

    Attributes
    ----------
    duration_s : float
        Length of each stream.
    frame_rate : float
        Shape frames stored per second (200).
    fem_rate : float
        Quasi-static FEM solves per second (25); the frames in between interpolate vertices linearly.
    audio_hop_s : float
        Hop of the overlap-add synthesis (0.01 s; the frames are Hann windows of twice that,
        :mod:`poe.sim.stream_synthesis`).
    camera_rate : float
        Camera frames (clouds and key points) per second (30, the structured-light camera's rate).
    profile_velocity : int
        Dynamixel Profile Velocity units (0.229 rev/min each): 100, the collector's setting.
    profile_acceleration : int
        Dynamixel Profile Acceleration units (214.577 rev/min^2 each): 20, the collector's setting.
    hold_s : (float, float)
        Uniform range of the hold at each waypoint.
    camera : bool
        Render the camera's clouds and key points (False: shapes only, faster).
    """

    duration_s: float = 20.0
    frame_rate: float = 200.0
    fem_rate: float = 25.0
    audio_hop_s: float = 0.01
    camera_rate: float = 30.0
    profile_velocity: int = 100
    profile_acceleration: int = 20
    hold_s: tuple[float, float] = (0.1, 0.8)
    camera: bool = True

    def __post_init__(self) -> None:
        for name in ("duration_s", "frame_rate", "fem_rate", "audio_hop_s", "camera_rate", "profile_velocity",
                     "profile_acceleration"):
            check_float(f"MotionConfig.{name}", getattr(self, name), minimum=0.0)
        check_range("MotionConfig.hold_s", self.hold_s)
        if self.fem_rate > self.frame_rate:
            raise ValueError(f"MotionConfig.fem_rate must be <= frame_rate = {self.frame_rate}, got {self.fem_rate}")

    @property
    def velocity_deg_s(self) -> float:
        return self.profile_velocity * _DEG_PER_S_PER_PROFILE_UNIT

    @property
    def acceleration_deg_s2(self) -> float:
        return self.profile_acceleration * _DEG_PER_S2_PER_ACCEL_UNIT


@dataclass
class MotionTrack:
    """Shapes of a moving finger sampled in time: the quasi-static solves, linear in between.

    Attributes
    ----------
    time : (S,) float64
        Times of the FEM solves (s since the stream start), strictly increasing.
    vertices : (S, n, 3) float32
        Deformed rest-mesh vertices (mm) at the solves.
    tensions : (S, t) float32
        Tendon tensions (N).
    servo_positions : (S, 2) int32
        Encoder readings (ticks).
    frame_time : (F,) float64
        The ``frame_rate`` grid, ``k / frame_rate``.
    goal_ticks : (F, 2) float64
        Commanded servo positions along the profile on that grid.
    """

    time: np.ndarray
    vertices: np.ndarray
    tensions: np.ndarray
    servo_positions: np.ndarray
    frame_time: np.ndarray
    goal_ticks: np.ndarray
    contact: object = None   # a poe.data.stream.StreamContact when the stream has contact episodes

    def _weights(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        x = np.interp(t, self.time, np.arange(len(self.time), dtype=np.float64))
        i0 = np.minimum(np.floor(x).astype(int), len(self.time) - 1)
        i1 = np.minimum(i0 + 1, len(self.time) - 1)
        return i0, i1, x - i0

    def at(self, t) -> np.ndarray:
        """Vertices (k, n, 3) float64 at times ``t`` (k,), linear between solves (clamped at the ends);
        exactly the stored float32 solve where ``t`` hits one."""
        i0, i1, a = self._weights(t)
        V0 = self.vertices[i0].astype(np.float64)
        a3 = a[:, None, None]
        return np.where(a3 == 0, V0, (1 - a3) * V0 + a3 * self.vertices[i1].astype(np.float64))

    def load_at(self, t) -> np.ndarray:
        """Total tendon tension (k,) N at times ``t`` (k,), linear between solves."""
        i0, i1, a = self._weights(t)
        load = self.tensions.astype(np.float64).sum(axis=1)
        return np.where(a == 0, load[i0], (1 - a) * load[i0] + a * load[i1])


def trapezoid_profile(distance: float, v_max: float, a_max: float, t: np.ndarray) -> np.ndarray:
    """Position (k,) along a rest-to-rest move of ``distance`` (>= 0) at times ``t`` (k,) from its start.

    Accelerates at ``a_max`` to ``v_max``, cruises, decelerates (a triangle when the move is too
    short to reach ``v_max``); before 0 the position is 0, after the end ``distance``.
    """
    t = np.asarray(t, dtype=np.float64)
    if distance <= 0:
        return np.zeros_like(t)
    ta, v_peak, tc = _trapezoid_phases(distance, v_max, a_max)
    T = 2 * ta + tc
    tt = np.clip(t, 0.0, T)
    acc = 0.5 * a_max * np.minimum(tt, ta) ** 2
    cruise = v_peak * np.clip(tt - ta, 0.0, tc)
    td = np.clip(tt - ta - tc, 0.0, ta)
    dec = v_peak * td - 0.5 * a_max * td**2
    return acc + cruise + dec


def _trapezoid_phases(distance: float, v_max: float, a_max: float) -> tuple[float, float, float]:
    """Acceleration time, peak speed and cruise time of a rest-to-rest move of ``distance`` > 0."""
    ta = v_max / a_max
    if distance < v_max * ta:          # triangular: never reaches v_max
        ta = math.sqrt(distance / a_max)
        return ta, a_max * ta, 0.0
    return ta, v_max, (distance - v_max * ta) / v_max


def _move_duration(distance: float, v_max: float, a_max: float) -> float:
    ta, _, tc = _trapezoid_phases(distance, v_max, a_max)
    return 2 * ta + tc


def plan_servo_motion(cfg: SimConfig, motion: MotionConfig, rng: np.random.Generator) -> tuple:
    """Goal ticks (F, 2) at the frame times (F,): random waypoints (uniform over the disk of servo
    rotations, as :func:`poe.sim.trajectories.plan_trajectory`), each servo on its own trapezoid,
    a uniform hold at each waypoint. Starts at the centre."""
    times, goals, _ = plan_servo_holds(cfg, motion, rng)
    return times, goals


def plan_servo_holds(cfg: SimConfig, motion: MotionConfig, rng: np.random.Generator) -> tuple:
    """:func:`plan_servo_motion` and its holds: times (F,), goal ticks (F, 2) and a list of
    ``(start, end)`` s of every hold at a waypoint (the servo goals constant), in time order."""
    sc = cfg.servo
    n = int(round(motion.duration_s * motion.frame_rate)) + 1
    times = np.arange(n) / motion.frame_rate
    r_mm = sc.pulley_radius
    v = np.radians(motion.velocity_deg_s) * r_mm       # mm/s of pulley arc
    a = np.radians(motion.acceleration_deg_s2) * r_mm
    max_mm = np.radians(sc.max_angle_deg) * r_mm
    goal_mm = np.zeros((n, 2))
    current, t0, holds = np.zeros(2), 0.0, []
    while t0 <= times[-1]:
        rad = max_mm * np.sqrt(rng.random())
        phi = rng.uniform(0, 2 * np.pi)
        target = np.array([rad * np.cos(phi), rad * np.sin(phi)])
        hold = rng.uniform(*motion.hold_s)
        delta = target - current
        dur = max(_move_duration(abs(d), v, a) for d in delta)
        sel = times >= t0
        for s in range(2):
            goal_mm[sel, s] = current[s] + np.sign(delta[s]) * trapezoid_profile(abs(delta[s]), v, a, times[sel] - t0)
        holds.append((t0 + dur, t0 + dur + hold))
        current, t0 = target, t0 + dur + hold
    return times, mm_to_ticks(goal_mm, sc), holds


def simulate_motion(twin: FingerTwin, motion: MotionConfig, rngs: dict, contact=None) -> MotionTrack:
    """Solve the twin along a planned motion; ``rngs`` has the ``trajectory`` and ``encoder`` streams
    (and ``arm`` with ``contact``).

    FEM at ``fem_rate`` (every ``round(frame_rate / fem_rate)``-th frame of the ``frame_rate`` grid, and
    the last), each solve warm-started from the previous one; :meth:`MotionTrack.at` interpolates.
    ``contact``: a :class:`poe.sim.motion_contact.StreamContactConfig` with episodes enabled adds the
    arm's contact episodes during holds (:mod:`poe.sim.motion_contact`); None or disabled: no arm.
    """
    cfg = twin.config
    times, goals, holds = plan_servo_holds(cfg, motion, rngs["trajectory"])
    stride = max(1, int(round(motion.frame_rate / motion.fem_rate)))
    solve_at = np.unique(np.append(np.arange(0, len(times), stride), len(times) - 1))
    if contact is not None and contact.enabled:
        from .motion_contact import simulate_contact_motion

        solved = simulate_contact_motion(twin, contact, rngs, goals, holds, solve_at, times)
        return MotionTrack(time=times[solve_at], frame_time=times, goal_ticks=goals, **solved)
    twin.reset()
    V, T, P, iters = [], [], [], []
    for k in solve_at:
        state = twin.step(goals[k], rngs["encoder"])
        V.append(state.surface.astype(np.float32))
        T.append(state.tensions.astype(np.float32))
        P.append(state.servo_positions)
        iters.append(state.result.iterations)
    logger.debug("motion: %d FEM solves, %.1f Newton iterations on average", len(solve_at), np.mean(iters))
    return MotionTrack(time=times[solve_at], vertices=np.asarray(V), tensions=np.asarray(T),
                       servo_positions=np.asarray(P).astype(np.int32), frame_time=times, goal_ticks=goals)
