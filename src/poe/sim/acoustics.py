"""Speaker-to-microphone transfer functions of the deformed finger, and the recorded audio.

Three physical ingredients, all evaluated on the deformed rest-mesh vertices:

1. **Cavity duct.** The cavity wall rings of the rest mesh are cut along the deformed centre line;
   each ring gives a station (centroid) and a cross-section (vector area of the ring polygon), so
   bending, stretching and probe indentation change segment lengths and areas.  Plane waves
   (:mod:`poe.sim.duct`), speaker as a volume-velocity source at the base, rigid apex.
2. **Per-microphone coupling.** The duct pressure at the mic's station crosses the local wall
   (loss growing with the deformed half-thickness and ~sqrt(f)); local axial stretch at the mic
   scales the coupling; a probe near a mic adds local damping.
3. **Structure-borne path** through the silicone from the speaker to the mic along the deformed
   wall (speed ``structure_speed``, attenuation growing with frequency and path length).

The source is the speaker as a voltage-driven moving-coil driver (:func:`speaker_volume_velocity`,
resonance ``speaker_f0`` / ``speaker_q``), and each microphone records through its own and the
codec's first-order high-pass (``mic_highpass``, ``adc_highpass``).  The audio is the *linear*
convolution of a longer drive with the impulse responses (``ir_length`` samples of warm-up), so no
ringing wraps around the clip.

Each mic point is a Gaussian-weighted combination of nearby rest vertices (of the cavity and the
outer wall), so mirror-symmetric states give exactly mirrored inputs.  Nuisances (gain and
response scatter, self-noise, room noise, servo whine, temperature drift of c) are added in
:meth:`AcousticModel.record`, each scaled by ``nuisance_scale``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..finger import Finger
from .config import AcousticsConfig
from .duct import duct_pressures, speed_of_sound

__all__ = ["AcousticModel", "adc_response", "first_order_highpass", "speaker_volume_velocity", "surface_point_weights"]


def speaker_volume_velocity(freqs: np.ndarray, f0: float, q: float) -> np.ndarray:
    """Volume velocity (f,) complex of a voltage-driven moving-coil speaker per unit drive.

    The diaphragm is a mass-spring-damper driven by a force proportional to the voltage: its volume
    acceleration is a second-order high-pass at ``f0`` with quality factor ``q``, so the volume
    velocity is ``(j f/f0) / (1 - (f/f0)^2 + j f/(q f0))``: rising as f below f0 (stiffness
    controlled), ``q`` at f0, falling as 1/f above (mass controlled; a baffled speaker's radiated
    pressure, the volume acceleration, is then flat). Into a closed cavity (a compliance, pressure
    ~ U / (j w C)) the pressure is flat below f0 instead of rising to DC. ``f0 = 0`` gives the
    ideal volume-velocity source (1 at every frequency).
    """
    f = np.asarray(freqs, dtype=float)
    if f0 == 0:
        return np.ones_like(f, dtype=complex)
    x = f / f0
    return 1j * x / (1 - x**2 + 1j * x / q)


def _acoustic_rngs(rng) -> dict:
    """``rng`` (one Generator, or a mapping with one per acoustic stream) as a dict of the four streams."""
    from .streams import ACOUSTIC_STREAMS

    if isinstance(rng, np.random.Generator):
        return dict.fromkeys(ACOUSTIC_STREAMS, rng)
    missing = [k for k in ACOUSTIC_STREAMS if k not in rng]
    if missing:
        raise ValueError(f"rng: expected a numpy Generator or a mapping with streams {list(ACOUSTIC_STREAMS)}, "
                         f"missing {missing}")
    return {k: rng[k] for k in ACOUSTIC_STREAMS}


def adc_response(freqs: np.ndarray, config: AcousticsConfig, microphone: bool = True) -> np.ndarray:
    """The recording chain (f,) complex: microphone and codec high-pass, and the codec's decimation low-pass.

    The low-pass is flat to ``adc_passband`` x sr and falls as a raised cosine to 0 at sr / 2 (a
    sigma-delta codec's decimation filter; without it the sampled responses jump at Nyquist and
    their inverse FFT rings for the whole buffer). ``adc_passband = 0.5`` leaves it out.
    ``microphone=False``: the codec alone (the loopback channel), without the microphone's high-pass.
    """
    f = np.asarray(freqs, dtype=float)
    hp = first_order_highpass(f, config.adc_highpass)
    if microphone:
        hp = hp * first_order_highpass(f, config.mic_highpass)
    edge, nyq = config.adc_passband * config.sr, 0.5 * config.sr
    if edge >= nyq:
        return hp
    t = np.clip((f - edge) / (nyq - edge), 0.0, 1.0)
    return hp * 0.5 * (1 + np.cos(np.pi * t))


def first_order_highpass(freqs: np.ndarray, fc: float) -> np.ndarray:
    """First-order high-pass ``(j f/fc) / (1 + j f/fc)`` (f,) complex; ``fc = 0`` gives 1 (no filter)."""
    f = np.asarray(freqs, dtype=float)
    if fc == 0:
        return np.ones_like(f, dtype=complex)
    x = 1j * f / fc
    return x / (1 + x)


def surface_point_weights(rest: np.ndarray, ids: np.ndarray, targets: np.ndarray, sigma: float = 1.5,
                          k: int = 12) -> sp.csr_matrix:
    """Rows of Gaussian weights over the rest vertices ``ids`` nearest to each target (t, 3).

    Returns a (t, n) matrix whose rows sum to 1; ``W @ V`` follows the targets on a deformed mesh.
    """
    tree = cKDTree(rest[ids])
    d, j = tree.query(targets, k=min(k, len(ids)))
    w = np.exp(-(d / sigma) ** 2)
    w /= w.sum(axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(targets)), j.shape[1])
    return sp.csr_matrix((w.ravel(), (rows, ids[j].ravel())), shape=(len(targets), len(rest)))


class AcousticModel:
    """Transfer functions and audio of one finger.

    Parameters
    ----------
    finger : Finger
    config : AcousticsConfig
    seed : int
        Seeds the device constants (per-mic gain and response scatter), fixed for a dataset.
    """

    def __init__(self, finger: Finger, config: AcousticsConfig, seed: int = 0):
        self.finger = finger
        self.config = config
        V = np.asarray(finger.vertices)
        r = np.hypot(V[:, 0], V[:, 1])
        z = V[:, 2]
        fc = finger.config
        cav = (np.abs(r - finger.cavity_radius(z)) < 1e-6) & (z <= fc.cavity_depth + 1e-9)
        cav_ids = np.flatnonzero(cav)
        zr = np.round(z[cav_ids], 6)
        rings = []
        for level in np.unique(zr):
            ids = cav_ids[zr == level]
            if len(ids) < 3:
                continue  # the apex pole closes the duct
            ang = np.arctan2(V[ids, 1], V[ids, 0])
            rings.append(ids[np.argsort(ang)])
        self.rings = rings
        self.apex_id = int(cav_ids[np.argmax(z[cav_ids])])   # the duct closes at the apex pole
        self.ring_heights = np.array([z[ring[0]] for ring in rings])
        self._ring_ptr = np.cumsum([0] + [len(rg) for rg in rings])
        self._ring_ids = np.concatenate(rings)
        self._ring_next = np.concatenate([np.roll(np.arange(a, b), -1)
                                          for a, b in zip(self._ring_ptr[:-1], self._ring_ptr[1:])])
        self._ring_of = np.repeat(np.arange(len(rings)), [len(rg) for rg in rings])
        # Mic stations and embedded points.
        mh = np.asarray(fc.mic_heights, dtype=float)
        if config.mic_height_offset is not None:   # opt-in: the mics sit off their nominal heights
            if len(config.mic_height_offset) != len(mh):
                raise ValueError(f"AcousticsConfig.mic_height_offset: expected {len(mh)} values (one per mic), "
                                 f"got {len(config.mic_height_offset)}")
            mh = mh + np.asarray(config.mic_height_offset, dtype=float)
        ma = np.radians(fc.mic_angles)
        self.mic_station = np.interp(mh, self.ring_heights, np.arange(len(rings)))
        outer_ids = np.asarray(finger.outer_ids)
        u = np.stack([np.cos(ma), np.sin(ma), np.zeros_like(ma)], axis=1)
        cav_pts = u * finger.cavity_radius(mh)[:, None] + np.stack([0 * mh, 0 * mh, mh], axis=1)
        out_pts = u * finger.outer_radius(mh)[:, None] + np.stack([0 * mh, 0 * mh, mh], axis=1)
        self.W_mic_cavity = surface_point_weights(V, cav_ids, cav_pts)
        self.W_mic_outer = surface_point_weights(V, outer_ids, out_pts)
        # Axial neighbours on the cavity wall (stretch) and the structure path along the wall.
        dz = 3.0
        self.W_up = surface_point_weights(V, cav_ids, cav_pts + [0, 0, dz])
        self.W_down = surface_point_weights(V, cav_ids, np.maximum(cav_pts - [0, 0, dz], [-1e9, -1e9, 0.5]))
        self._stretch_rest = None
        path_rows = []
        self.path_segments = 10
        for j in range(len(mh)):
            hs = np.linspace(0.5, mh[j], self.path_segments + 1)
            pc = u[j] * finger.cavity_radius(hs)[:, None] + np.outer(hs, [0, 0, 1])
            po = u[j] * finger.outer_radius(hs)[:, None] + np.outer(hs, [0, 0, 1])
            path_rows.append(0.5 * (surface_point_weights(V, cav_ids, pc) + surface_point_weights(V, outer_ids, po)))
        self.W_path = sp.vstack(path_rows).tocsr()
        # Device constants: per-mic gain and a smooth response ripple (log-frequency cosines).
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7001]))
        n_mics = finger.n_mics
        self.gain_db = rng.normal(0.0, config.nuisance("gain_scatter_db"), n_mics)
        self._ripple = rng.normal(0.0, config.nuisance("response_scatter_db") / np.sqrt(2), (n_mics, 3, 2))
        self._set_device_constants(config, n_mics)
        self.rest_geometry = self.geometry(V)
        self._duct_ref: float | None = None
        # the last duct solve (its inputs' bytes, pressures): a gripper's cross-talk asks for the same
        # deformed duct as the finger's own recording; the same inputs give the same bits
        self._duct_memo: tuple | None = None
        self._scale: float | None = None
        self._scale = self._reference_scale(V)

    def _set_device_constants(self, config: AcousticsConfig, n_mics: int) -> None:
        """Stated per-mic gain / ripple (opt-in, a calibrated twin) replace the seeded draws."""
        if config.mic_gain_db is not None:
            if len(config.mic_gain_db) != n_mics:
                raise ValueError(f"AcousticsConfig.mic_gain_db: expected {n_mics} values (one per mic), "
                                 f"got {len(config.mic_gain_db)}")
            self.gain_db = np.asarray(config.mic_gain_db, dtype=float)
        if config.mic_ripple_db is not None:
            if len(config.mic_ripple_db) != n_mics:
                raise ValueError(f"AcousticsConfig.mic_ripple_db: expected {n_mics} rows (one per mic), "
                                 f"got {len(config.mic_ripple_db)}")
            self._ripple = np.asarray(config.mic_ripple_db, dtype=float).reshape(n_mics, 3, 2)

    @staticmethod
    def ripple_basis(freqs: np.ndarray) -> np.ndarray:
        """The device ripple's basis (6, f) at ``freqs`` Hz: cos / sin of q * log2(f / 125 Hz), q = 1..3.

        The ripple in dB of a mic is ``coefficients (6,) @ basis`` (order c1, s1, c2, s2, c3, s3,
        ``AcousticsConfig.mic_ripple_db``); constant below 50 Hz.
        """
        lf = np.log2(np.maximum(np.asarray(freqs, dtype=float), 50.0) / 125.0)
        return np.stack([fn((q + 1) * lf) for q in range(3) for fn in (np.cos, np.sin)])

    # -- geometry of a deformed state -----------------------------------------------------
    def geometry(self, vertices: np.ndarray) -> dict:
        """Duct stations/areas and per-mic wall quantities of deformed ``vertices`` (n, 3)."""
        V = np.asarray(vertices, dtype=np.float64)
        P = V[self._ring_ids]
        n_r = len(self.rings)
        cent = np.stack([np.bincount(self._ring_of, P[:, d], n_r) for d in range(3)], axis=1)
        cent /= np.bincount(self._ring_of, minlength=n_r)[:, None]
        rel = P - cent[self._ring_of]
        cross = np.cross(rel, rel[self._ring_next])
        vec_area = 0.5 * np.stack([np.bincount(self._ring_of, cross[:, d], n_r) for d in range(3)], axis=1)
        areas = np.linalg.norm(vec_area, axis=1)
        cent = np.vstack([cent, V[self.apex_id]])
        areas = np.append(areas, 0.0)
        lengths = np.linalg.norm(np.diff(cent, axis=0), axis=1)
        seg_area = 0.5 * (areas[:-1] + areas[1:])
        mic_c = self.W_mic_cavity @ V
        mic_o = self.W_mic_outer @ V
        thickness = np.linalg.norm(mic_o - mic_c, axis=1)
        stretch = np.linalg.norm(self.W_up @ V - self.W_down @ V, axis=1)
        path = (self.W_path @ V).reshape(len(thickness), self.path_segments + 1, 3)
        path_len = np.linalg.norm(np.diff(path, axis=1), axis=2).sum(axis=1)
        return {"lengths": lengths, "areas": seg_area, "ring_areas": areas, "centres": cent,
                "thickness": thickness, "stretch": stretch, "path": path_len, "mic_outer": mic_o}

    # -- transfer functions -----------------------------------------------------------------
    def _duct(self, lengths, areas, f, c) -> np.ndarray:
        """:func:`duct_pressures` of the deformed duct, remembered for the last inputs (read-only)."""
        cfg = self.config
        key = (np.shape(lengths), np.asarray(lengths, np.float64).tobytes(), np.asarray(areas, np.float64).tobytes(),
               np.asarray(f, np.float64).tobytes(), float(c), float(cfg.duct_loss), cfg.radiation_end)
        if self._duct_memo is not None and self._duct_memo[0] == key:
            return self._duct_memo[1]
        p = duct_pressures(lengths, areas, f, c, loss=cfg.duct_loss, far_end=cfg.radiation_end)
        self._duct_memo = (key, p)
        return p

    def transfer(self, vertices: np.ndarray, freqs: np.ndarray, temperature: float | None = None,
                 contact_point: np.ndarray | None = None, contact_depth: float = 0.0,
                 device: bool = True) -> np.ndarray:
        """Complex drive-to-mic transfer functions (n_mics, f) at ``freqs`` (f,) Hz (0 allowed).

        The drive voltage moves the speaker (:func:`speaker_volume_velocity`), the duct, wall and
        structure paths carry its volume velocity to each microphone, and the microphone's and the
        codec's high-pass (:func:`first_order_highpass`) shape the recording. ``device=False``
        leaves out the per-mic gain/response scatter.
        """
        cfg = self.config
        g = self.geometry(vertices)
        rest = self.rest_geometry
        c = speed_of_sound(cfg.temperature if temperature is None else temperature)
        f_true = np.asarray(freqs, dtype=float)
        f = np.maximum(f_true, 1.0)   # the paths below are evaluated from 1 Hz; the filters vanish at DC
        p = self._duct(g["lengths"], g["areas"], f, c)
        st = self.mic_station
        i0 = np.clip(np.floor(st).astype(int), 0, len(p) - 2)
        t = (st - i0)[:, None]
        duct = (1 - t) * p[i0] + t * p[i0 + 1]                          # (m, f)
        fk = f[None, :] / 1000.0
        half_wall = 0.5 * g["thickness"][:, None]
        coupling = np.exp(-cfg.wall_loss * half_wall * np.sqrt(fk)) * (g["stretch"] / rest["stretch"])[:, None]
        if self._duct_ref is None:  # the first call (rest state) fixes the structure-path level
            self._duct_ref = float(np.median(np.abs(duct * coupling)))
        ref = self._duct_ref
        s = g["path"][:, None]
        struct = cfg.structure_level * ref * np.exp(-cfg.structure_loss * s * fk) * (rest["path"][:, None] / s) \
            * np.exp(-2j * np.pi * f[None, :] * (s * 1e-3) / cfg.structure_speed)
        H = coupling * duct + struct
        if contact_point is not None and contact_depth > 0 and cfg.contact_damping > 0:
            d = np.linalg.norm(g["mic_outer"] - np.asarray(contact_point)[None, :], axis=1)
            strength = cfg.contact_damping * (1 - np.exp(-contact_depth / 3.0)) * np.exp(-(d / cfg.contact_width) ** 2)
            H = H * (1 - strength[:, None] * (0.5 + 0.5 * np.minimum(fk / 8.0, 1.0)))
        if device:
            H = H * self.device_gain(f)
        H = H * (speaker_volume_velocity(f_true, cfg.speaker_f0, cfg.speaker_q) * adc_response(f_true, cfg))[None, :]
        if self._scale is not None:
            H = H * self._scale
        return H

    def device_gain(self, freqs: np.ndarray) -> np.ndarray:
        """The per-mic gain and response scatter (n_mics, f) real at ``freqs`` (as :meth:`transfer` applies it)."""
        f = np.maximum(np.asarray(freqs, dtype=float), 1.0)
        lf = np.log2(np.maximum(f, 50.0) / 125.0)[None, :]   # constant below the microphones' roll-off
        ripple = sum(self._ripple[:, q, 0:1] * np.cos((q + 1) * lf) + self._ripple[:, q, 1:2] * np.sin((q + 1) * lf)
                     for q in range(3))
        return 10 ** ((self.gain_db[:, None] + ripple + self._speaker_db(f)) / 20)

    def _speaker_db(self, freqs: np.ndarray) -> np.ndarray | float:
        """The opt-in speaker response (1, f) dB (``speaker_response_db`` on :meth:`ripple_basis`), or 0."""
        if self.config.speaker_response_db is None:
            return 0.0
        return (np.asarray(self.config.speaker_response_db, dtype=float) @ self.ripple_basis(freqs))[None, :]

    def _reference_scale(self, rest_vertices: np.ndarray) -> float:
        f = np.fft.rfftfreq(2048, 1 / self.config.sr)
        H = self.transfer(rest_vertices, f, device=False)
        rms = np.sqrt(np.mean(np.abs(H[:, 1:]) ** 2))           # white-noise output rms per unit input
        return 1.0 / rms

    # -- audio ----------------------------------------------------------------------------
    def excitation(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Speaker signal (n,) float64 with unit rms (white noise or a log chirp)."""
        cfg = self.config
        if cfg.excitation == "white":
            return rng.standard_normal(n)
        t = np.arange(n) / cfg.sr
        f0, f1 = cfg.chirp_band
        T = n / cfg.sr
        k = np.log(f1 / f0)
        return np.sqrt(2) * np.sin(2 * np.pi * f0 * T / k * (np.exp(t / T * k) - 1))

    def record(self, vertices: np.ndarray, n_samples: int, rng: np.random.Generator, *,
               temperature: float | None = None, contact_point: np.ndarray | None = None,
               contact_depth: float = 0.0, servo_load: float = 0.0, nuisances: bool = True,
               reference: bool = False, drive: np.ndarray | None = None, extra: np.ndarray | None = None,
               speaker: bool = True):
        """Simulated recording (n_mics, n_samples) float64 in full-scale units (|x| <= 1 fits int16).

        With ``reference=True`` returns ``(y, ref)``: ``ref`` (1, n_samples) is the drive as the
        loopback channel records it (:meth:`loopback`).

        Parameters
        ----------
        vertices : (n, 3) float
            Deformed rest-mesh vertices.
        n_samples : int
        rng : numpy Generator or mapping of them
            Draws the excitation and the noises (same seed, same audio): one Generator for all, or
            one per stream (``excitation``, ``self_noise``, ``room_noise``, ``servo_whine``,
            :data:`poe.sim.streams.ACOUSTIC_STREAMS`), so that no level changes another's draws.
        servo_load : float
            Total tendon tension (N), which sets the servo whine level.
        nuisances : bool
            False gives the clean filtered excitation (for validation).
        drive : (n_samples + ir_length,) float, optional
            The speaker drive at full level instead of one drawn from the ``excitation`` stream
            (a gripper's excitation scheme, :mod:`poe.audio.excitation`); not drawn then.
        extra : (n_mics, n_samples) float, optional
            Other sources' sound at the microphones (a gripper's cross-talk), added before the nuisances.
        speaker : bool
            False: the speaker is silent (room silence of the repeatability protocol); the excitation
            is still drawn, so the noises' streams stay where they are.
        """
        cfg = self.config
        rs = _acoustic_rngs(rng)
        e = self.excitation(n_samples + cfg.ir_length, rs["excitation"]) * cfg.level if drive is None \
            else np.asarray(drive, dtype=np.float64)
        if not speaker:
            e = np.zeros_like(e)
        h = self.impulse_response(vertices, temperature=temperature, contact_point=contact_point,
                                  contact_depth=contact_depth, device=nuisances)
        y = self.render(e, h, n_samples)
        if extra is not None:
            y = y + extra
        ref = self.loopback(e, n_samples) if reference else None
        if not nuisances:
            return (y, ref) if reference else y
        m = y.shape[0]
        y = y + cfg.nuisance("self_noise") * rs["self_noise"].standard_normal((m, n_samples))
        # Room noise: one pink-ish source reaching every mic with a slightly different gain, through
        # the microphones' and the codec's high-pass (stationary noise: generated per clip).
        w = np.fft.rfft(rs["room_noise"].standard_normal(n_samples))
        fr = np.fft.rfftfreq(n_samples, 1 / cfg.sr)
        hp = adc_response(fr, cfg)
        pink = np.fft.irfft(w * hp / np.sqrt(np.maximum(fr, 20.0) / 20.0), n=n_samples)
        pink *= cfg.nuisance("room_noise") / max(pink.std(), 1e-12)
        y = y + pink[None, :] * (1 + 0.1 * rs["room_noise"].standard_normal((m, 1)))
        wr = rs["servo_whine"]   # drawn whether or not the whine sounds: the stream's later draws stay put
        jitter, phases, gains = wr.standard_normal(), wr.uniform(0, 2 * np.pi, 4), wr.standard_normal((m, 1))
        if cfg.nuisance("servo_noise") > 0 and servo_load > 0:
            t = np.arange(n_samples) / cfg.sr
            f0 = cfg.servo_fundamental * (1 + 0.01 * jitter)
            whine = sum(np.sin(2 * np.pi * h * f0 * t + phases[h - 1]) / h for h in range(1, 5))
            y = y + cfg.nuisance("servo_noise") * servo_load * whine[None, :] * (1 + 0.2 * gains)
        return (y, ref) if reference else y

    def impulse_response(self, vertices: np.ndarray, **kwargs) -> np.ndarray:
        """Drive-to-mic impulse responses (n_mics, ir_length) of deformed ``vertices`` (n, 3).

        The inverse FFT of :meth:`transfer` on an ``ir_length`` grid (keyword arguments as there),
        delayed by ``adc_latency`` samples: the codec's linear-phase decimation filter delays every
        channel alike, and the model's zero-phase factors (wall loss, device ripple, decimation
        taper) reach that far before t = 0. The response has decayed well before ``ir_length``
        (docs/sim.md measures the tail).
        """
        n = int(self.config.ir_length)
        h = np.fft.irfft(self.transfer(vertices, np.fft.rfftfreq(n, 1 / self.config.sr), **kwargs), n=n, axis=1)
        return np.roll(h, int(self.config.adc_latency), axis=1)

    @staticmethod
    def render(drive: np.ndarray, h: np.ndarray, n_samples: int) -> np.ndarray:
        """The last ``n_samples`` of the linear convolution of ``drive`` (n,) with ``h`` (m, L), n >= n_samples + L.

        Every returned sample has the full response history (the first L samples of ``drive`` are
        its warm-up), so nothing wraps around: an impulse late in the clip leaves no trace earlier.
        Returns (m, n_samples).
        """
        from scipy.signal import oaconvolve

        n, L = len(drive), h.shape[1]
        if n < n_samples + L:
            raise ValueError(f"render: drive of {n} samples is shorter than n_samples + len(h) = {n_samples + L}")
        y = oaconvolve(drive[None, n - n_samples - L + 1:], h, mode="valid", axes=1)
        return y[:, -n_samples:]

    def loopback(self, drive: np.ndarray, n_samples: int) -> np.ndarray:
        """The loopback channel (1, n_samples) for ``drive`` (n,): the drive through the codec's ADC.

        ``reference_gain`` x the codec's filters (:func:`adc_response` without the microphone's
        high-pass: ``adc_highpass`` and the decimation low-pass) x a delay of ``adc_latency +
        reference_delay`` samples (the microphones have the same
        ``adc_latency``), by linear convolution (:meth:`render`, needs n >= n_samples + ir_length); quantise with :meth:`to_dtype`.
        """
        cfg = self.config
        n_ir = int(cfg.ir_length)
        delay = int(cfg.reference_delay) + int(cfg.adc_latency)
        if delay >= n_ir:
            raise ValueError(f"reference_delay + adc_latency must be below ir_length = {n_ir}, got {delay}")
        fr = np.fft.rfftfreq(n_ir, 1 / cfg.sr)
        H = cfg.reference_gain * adc_response(fr, cfg, microphone=False) * np.exp(-2j * np.pi * fr * delay / cfg.sr)
        return self.render(drive, np.fft.irfft(H, n=n_ir)[None, :], n_samples)

    def to_dtype(self, y: np.ndarray) -> np.ndarray:
        """Convert full-scale float audio to the configured raw dtype (int16 scale 32768)."""
        if self.config.dtype == "float32":
            return y.astype(np.float32)
        return np.clip(np.round(y * 32768.0), -32768, 32767).astype(np.int16)
