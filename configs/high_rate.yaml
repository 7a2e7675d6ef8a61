# Shape at 100 Hz while the finger moves (issue 27; docs/moving_twin.md):
#   poe-eval --config configs/high_rate.yaml
# The static twin (data:) trains today's 0.25 s POE-M; moving-twin streams of the same twin
# (high_rate.motion, cached in data/sim/streams/<name>-<hash>-sNNN.h5) train POE-M on short windows
# and score every estimate against the shape at the newest audio sample of its window.
# Sized for the shared 2-core machine: 400 static samples, 4 + 1 streams of 12 s.
task: high_rate
name: high_rate
out_dir: runs
seed: 0
data:
  path: null
  sim_config: configs/sim/default.yaml
  sim_overrides: [n_samples=400]
  workers: 1
high_rate:
  model_config: configs/poem.yaml
  model_overrides: []
  motion:
    duration_s: 12.0
    frame_rate: 200.0
    fem_rate: 25.0
    audio_hop_s: 0.01
    camera_rate: 30.0
    camera: true
  contact:                   # opt-in contact episodes in the streams (poe.sim.motion_contact); 0: none
    episode_probability: 0.0
    min_hold_s: 0.3
  train_streams: 4
  test_streams: 1
  windows_s: [0.02, 0.05, 0.1, 0.25]
  hops_s: [0.01]
  kinds: [power, power_relative]
  baseline_window_s: 0.25
  baseline_hop_s: 0.0315
  kalman_accel_std: 2000.0
  kalman_meas_std: 3.0
  block_s: 1.0
  n_resamples: 2000
  timing_frames: 100
