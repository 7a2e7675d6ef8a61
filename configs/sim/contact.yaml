# The twin for the contact table (issue 17): the default twin's physics (every knob as
# configs/sim/default.yaml, argued in docs/sim.md) with more samples and more contact episodes,
# because the contact estimators are data-starved on the default file (58 test contacts).
# Only the run size and the data-collection protocol differ: n_samples 3,000 (default 1,200) and
# contact.episode_probability 0.5 (default 0.3: the chance that a hold becomes a contact episode).
# Cost: see docs/contact.md.
name: contact
seed: 0
n_samples: 3000
trajectories_per_shard: 2
trajectory:
  samples_per_trajectory: 25
contact:
  episode_probability: 0.5
