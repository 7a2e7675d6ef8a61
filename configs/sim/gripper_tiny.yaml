# A tiny 3-finger gripper twin for tests (12 samples).
name: gripper_tiny
sim:
  seed: 0
  n_samples: 12
  trajectory:
    samples_per_trajectory: 6
  camera:
    n_points: 400
