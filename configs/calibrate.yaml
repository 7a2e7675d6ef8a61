# poe-calibrate --config configs/calibrate.yaml --data recording.h5 (docs/calibration.md)
# Starts from the default twin; fits what a lab cannot measure directly. Bounds: docs/calibration.md
# ("Parameters and bounds"); override one with bounds: {fem.youngs_modulus: [0.35, 0.7]}.
base: configs/sim/default.yaml
parameters: [fem.youngs_modulus, servo.tendon_offsets, servo.play, servo.channel_friction]
bounds: {}
max_samples: 300          # contact-free samples compared (whole trajectories)
outlier_sigma: 5.0
bootstrap: 200
seed: 0
workers: 1                # FEM replays in parallel (process pool; backend: ray for a cluster)
backend: process
name: calibrated
optimiser:
  max_nfev: 40            # residual evaluations; + 7 replays per iteration for the Jacobian
  diff_step: 0.03
  loss: soft_l1
  f_scale: 3.0
  xtol: 0.01              # ~1 % of each bound range (the targets ask for 10 %)
  ftol: 0.001
  marker_sigma: 0.5
  cloud_sigma: 0.5
acoustics:
  enabled: true
  ripple: true
  fmin: 200.0
  fmax: 7000.0
  max_noise_excess_db: 0.5
