# The default twin dataset for the main job (>= 1,000 samples; a few minutes on 2 cores).
# Every default of the twin is argued in docs/sim.md ("Defaults and why"). Knobs for a sensitivity
# grid, as dotted overrides: contact.travel_scale (1.0), servo.channel_friction (0.3),
# acoustics.nuisance_scale (1.0); also contact.episode_probability (0.3), camera.nuisances (true).
name: default
seed: 0
n_samples: 1200
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
