"""Names of the fields of the format-v1 HDF5 layout (documented in data/README.md)."""

from __future__ import annotations

FORMAT_VERSION = 1

ROOT_ATTRS = ("format_version", "source", "poe_version", "created", "split_seed", "user_attrs")

FINGER_GROUP = "finger"
FINGER_DATASETS = ("vertices", "faces", "base_ids", "keypoint_ids")

AUDIO_GROUP = "audio"
AUDIO_ATTRS = ("sr", "channel_map")

SAMPLES_GROUP = "samples"
# name -> (per-sample trailing shape keys, dtype). Shape keys are resolved by the writer.
SAMPLE_FIELDS = {
    "audio": (("n_mics", "n_clip"), None),  # int16 or float32, fixed by the first sample
    "servo_positions": ((2,), "int32"),
    "keypoints": (("n_keypoints", 3), "float32"),
    "keypoint_visible": (("n_keypoints",), "bool"),
    "timestamp": ((), "float64"),
    "trajectory": ((), "int32"),
    "contact": ((), "bool"),
    "contact_point": ((3,), "float32"),
    "contact_depth": ((), "float32"),
}
# Optional per-sample fields: present for every sample of a file or absent from it.
CONTACT_FORCE = "contact_force"  # (N,) float32, newtons (the twin writes it; the collector only with a force sensor)
CLOUD_POINTS = "cloud_points"
CLOUD_OFFSETS = "cloud_offsets"
MESH_VERTICES = "mesh_vertices"
REFERENCE = "reference"  # (N, r, n_clip) like audio: the speaker drive as recorded by the loopback channel(s)
BACKGROUND_REFERENCE = "background_reference"  # (r, n_bg) in audio/, next to audio/background
NO_REFERENCE = "has no 'samples/reference' (recorded without a loopback channel)"
TENDON_TENSION = "tendon_tension"  # (N, t) float32 N: each tendon's tension (the twin)
AUDIO_FINITE = "audio_finite"  # (N, M) bool: every value of the mic's clip is finite (NaN/inf: False)
MIC_STATUS = "mic_status"  # (N, M) uint8 codes of MIC_STATUS_CODES, one per sample and microphone (the collector)
#: ``samples/mic_status`` code -> microphone status (code 0 = "ok"); fixed by the format, stored with the
#: field as its attribute ``codes`` (JSON); the names are :data:`poe.audio.health.STATUSES`
MIC_STATUS_CODES = ("ok", "dead", "clipped", "noisy")
N_SAMPLES_ATTR = "n_samples"

SPLIT_GROUP = "split"

# the repeatability protocol's recording (attribute ``protocol``, docs/calibration.md): its conditions
REPEATABILITY_CONDITIONS = ("holding", "torque_off", "silence")


def repeatability_conditions(n_poses: int, n_clips: int) -> list[str]:
    """Each sample's condition, in recording order: ``n_clips`` clips at each of ``n_poses`` poses
    with the servos holding, then ``n_clips`` with torque off and ``n_clips`` of silence."""
    holding, torque_off, silence = REPEATABILITY_CONDITIONS
    return [holding] * (int(n_poses) * int(n_clips)) + [torque_off] * int(n_clips) + [silence] * int(n_clips)
