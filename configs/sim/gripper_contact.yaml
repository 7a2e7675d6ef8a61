# The 3-finger gripper twin of configs/sim/gripper.yaml with finger-finger contact (docs/gripper.md,
# "Finger-finger contact"): touching fingers solved together, frictionless penalty between them;
# about 2.5x the simulation CPU time. poe.sim.gripper_generate.simulate_gripper
name: gripper_contact
sim:
  seed: 0
  n_samples: 1200
  trajectory:
    samples_per_trajectory: 25
gripper:
  n_fingers: 3
  palm_radius: 40.0
  tilt_deg: 10.0
grasp:
  report_interpenetration: true
crosstalk:
  enabled: true
excitation:
  scheme: independent
finger_contact:
  enabled: true
