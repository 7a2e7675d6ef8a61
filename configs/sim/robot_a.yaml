# Stand-in for a robot, IN FAMILY (docs/calibration.md): a twin whose parameters that poe-calibrate fits
# differ from the default within the calibration bounds (configs/calibrate.yaml). It plays "the lab's
# finger" until a real recording exists. Calibrating against it uses only its recording (the .h5),
# never this file: the file's config attribute is not read by poe.calibrate.
# Another seed: other trajectories, other per-mic gains / ripple drawn from the same scatter.
name: robot_a
seed: 101
n_samples: 300
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
fem:
  youngs_modulus: 0.42           # default 0.5 MPa; bounds [0.30, 0.80]
servo:
  play: 1.05                     # default 0.8 mm; bounds [0.2, 1.6]
  channel_friction: 0.22         # default 0.3; bounds [0.05, 0.6]
  tendon_offsets: [-0.6, 0.1, -0.9, -0.3]   # default: drawn from (-1.0, 0.25) with the seed; bounds [-1.5, 0.5]
