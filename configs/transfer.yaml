# From the twin to a robot (issue 25 item 4): poe-eval --config configs/transfer.yaml
# Against each stand-in (configs/sim/robot_a.yaml in family, robot_b.yaml out of family), POE-M on the
# stand-in's test split (its last whole trajectories, >= n_test samples) for: robot-only training on the first
# N samples; zero-shot from the default, the domain-randomised (configs/sim/randomized.yaml) and the calibrated
# twin; each twin + fine-tuning (init.from_run) at each N. docs/calibration.md ("Transfer").
task: transfer
name: transfer
out_dir: runs
seed: 0
transfer:
  standins:
    - {name: robot_a, sim_config: configs/sim/robot_a.yaml}
    - {name: robot_b, sim_config: configs/sim/robot_b.yaml}
  robot_samples: 1300          # simulated per stand-in: max(n_values) + n_test
  n_test: 300
  n_values: [50, 100, 300, 1000]
  twins:
    - {name: default, sim_config: configs/sim/default.yaml}
    - {name: randomized, sim_config: configs/sim/randomized.yaml}
  twin_overrides: []            # every twin (and the calibrated one) at default.yaml's 1,200 samples
  calibration:
    enabled: true
    config: configs/calibrate.yaml
    max_samples: 50            # compared samples (whole trajectories from the recording's start), <= min(n_values)
    overrides: [optimiser.max_nfev=16, bootstrap=50]
  model: configs/poem.yaml
  train_overrides: []
  finetune_overrides: []        # e.g. [init.freeze=hidden]
  n_points: 6000                # as Table I
  floors: true
  bootstrap_resamples: 10000
  sim_workers: 2
  workers: 2                    # training runs in parallel (poe.parallel: process pool, or backend: ray)
  backend: process
