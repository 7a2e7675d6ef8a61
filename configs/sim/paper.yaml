# The paper's dataset size: 5,200 samples, split 80:20 (train 4,160 / test 1,040).
name: paper
seed: 0
n_samples: 5200
trajectories_per_shard: 4
trajectory:
  samples_per_trajectory: 26
