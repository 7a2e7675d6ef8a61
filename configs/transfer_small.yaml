# The transfer grid reduced to run in about 20 min on a loaded 2-core machine (docs/calibration.md, "Transfer"):
# one stand-in (robot_a), N = 50, 100, 1000, a cheap calibration (<= 30 compared samples, 8 residual
# evaluations), 200 test samples. The full grid: configs/transfer.yaml.
task: transfer
name: transfer_small
out_dir: runs
seed: 0
transfer:
  standins:
    - {name: robot_a, sim_config: configs/sim/robot_a.yaml}
  robot_samples: 1200
  n_test: 200
  n_values: [50, 100, 1000]
  twins:
    - {name: default, sim_config: configs/sim/default.yaml}
    - {name: randomized, sim_config: configs/sim/randomized.yaml}
  twin_overrides: []
  calibration:
    enabled: true
    config: configs/calibrate.yaml
    max_samples: 30
    overrides: [optimiser.max_nfev=8, bootstrap=20]
  model: configs/poem.yaml
  n_points: 6000
  floors: true
  bootstrap_resamples: 10000
  sim_workers: 2
  workers: 2
  backend: process
