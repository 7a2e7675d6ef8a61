# A tiny twin dataset for CI and tests (~60 samples, well under a minute).
name: tiny
seed: 0
n_samples: 60
trajectories_per_shard: 1
trajectory:
  samples_per_trajectory: 15
camera:
  n_points: 800
