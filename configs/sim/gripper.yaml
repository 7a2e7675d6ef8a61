# A 3-finger gripper twin (docs/gripper.md): the default finger twin on a 40 mm palm, grasped objects,
# cross-talk on, independent noises. poe.sim.gripper_generate.simulate_gripper
name: gripper
sim:
  seed: 0
  n_samples: 1200
  trajectory:
    samples_per_trajectory: 25
gripper:
  n_fingers: 3
  palm_radius: 40.0
  tilt_deg: 10.0
crosstalk:
  enabled: true
excitation:
  scheme: independent
