# Per-finger Table I of a 3-finger gripper twin under cross-talk and excitation schemes (docs/gripper.md):
# poe-eval --config configs/gripper_table.yaml
task: gripper_table
name: gripper_table
out_dir: runs
seed: 0
data:
  workers: 1
gripper_table:
  sim_config: configs/sim/gripper.yaml
  sim_overrides: []
  data_dir: data/sim
  poem_config: configs/poem.yaml
  knn_config: configs/position_knn.yaml
  n_points: 6000
  bootstrap_resamples: 10000
  figure: true
  train_overrides: []
  conditions:
    - {label: alone power, crosstalk: false, scheme: independent, kind: power}
    - {label: alone transfer, crosstalk: false, scheme: independent, kind: transfer}
    - {label: naive power, crosstalk: true, scheme: same, kind: power}
    - {label: naive transfer, crosstalk: true, scheme: same, kind: transfer}
    - {label: independent transfer, crosstalk: true, scheme: independent, kind: transfer}
    - {label: independent all-drives transfer, crosstalk: true, scheme: independent, kind: transfer, references: all}
    - {label: bands transfer, crosstalk: true, scheme: bands, kind: transfer}
    - {label: slots transfer, crosstalk: true, scheme: slots, kind: transfer}
    - {label: alone mls transfer, crosstalk: false, scheme: mls, kind: transfer}   # the MLS rows' baseline
    - {label: mls transfer, crosstalk: true, scheme: mls, kind: transfer}
    - {label: mls all-drives transfer, crosstalk: true, scheme: mls, kind: transfer, references: all}
