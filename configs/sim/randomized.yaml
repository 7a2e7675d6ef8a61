# The domain-randomised twin (docs/calibration.md, "Transfer"): the default twin (configs/sim/default.yaml,
# the same seed and run size) with its mechanical parameters redrawn uniformly within the calibration
# bounds (src/poe/calibrate/parameters.py, argued in docs/calibration.md) for every trajectory
# (poe.sim.randomize; tests/sim/test_randomize.py checks these equal the bounds there).
name: randomized
seed: 0
n_samples: 1200
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
randomize:
  fem.youngs_modulus: [0.30, 0.80]
  servo.play: [0.2, 1.6]
  servo.channel_friction: [0.05, 0.6]
  servo.tendon_offsets: [-1.5, 0.5]
