# Stand-in for a robot, OUT OF FAMILY (docs/calibration.md): robot_a's calibrated parameters plus two
# physical differences that poe-calibrate does NOT fit (configs/calibrate.yaml leaves them out):
#  - microphone 3 sits 4 mm above its nominal height along the wall (acoustics.mic_height_offset; the
#    file's finger still states the nominal heights, as a lab's CAD would);
#  - a stiffer tip: the last 15 mm of the finger are cast 3x stiffer (fem.tip_stiffness_factor).
# The residual the calibration cannot remove is what such model error leaves. Calibrating against it
# uses only its recording, never this file.
name: robot_b
seed: 102
n_samples: 300
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
fem:
  youngs_modulus: 0.42
  tip_stiffness_factor: 3.0
  tip_stiff_length: 15.0
servo:
  play: 1.05
  channel_friction: 0.22
  tendon_offsets: [-0.6, 0.1, -0.9, -0.3]
acoustics:
  mic_height_offset: [0.0, 0.0, 4.0, 0.0, 0.0, 0.0]
