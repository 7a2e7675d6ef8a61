# The default twin dataset for the main job (>= 1,000 samples; a few minutes on 2 cores).
name: default
seed: 0
n_samples: 1200
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
