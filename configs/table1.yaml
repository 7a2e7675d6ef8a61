# Table I of the paper on the digital twin: `poe-eval --config configs/table1.yaml`
task: table1
name: table1
out_dir: runs
seed: 0
data:
  path: null                       # an existing format-v1 file (e.g. a collected dataset) instead of the twin
  sim_config: configs/sim/default.yaml
  sim_overrides: []
  expected_content_hash: 8fd03f8be3c38728ff6d740cdc6aab8dab6211235d8b4779a5c254d795f20d4e   # the README table's dataset (poe-eval warns when it differs)
table1:
  figure_samples: 4
  n_points: 6000                   # every method scored as 6,000 points: the rows' floors agree (docs/evaluation.md); null: native outputs
  floors: true                     # score a perfect prediction in each row's representation
  bootstrap_resamples: 10000       # claims: 95 % paired bootstrap intervals, seeded by `seed`
  train_overrides: []
  claims: [{kind: paper}]          # the paper's claims; or e.g. {kind: lower_mean, a: POE-M, b: Position-KNN}
  min_samples: 20                  # fewer test samples per group (or in the worst 5 %): "not enough data"
  workers: 2                       # POE-M's three rows (train.threads: 1) trained and scored in 2 worker processes beside the others: the same numbers
  rows:
    - {label: Position-KNN, input: servo positions, config: configs/position_knn.yaml, paper_mean: 5.67, paper_max: 20.21}
    - {label: POE-KNN, input: audio (all mics), config: configs/poe_knn.yaml, paper_mean: 5.93, paper_max: 17.02}
    - {label: POE-DeepSoRo, input: audio (all mics), config: configs/deepsoro.yaml, paper_mean: 4.89, paper_max: 15.33}
    - {label: POE-M -mic1, input: audio (without mic1), config: configs/poem_no_mic1.yaml, paper_mean: 5.46, paper_max: 13.11}
    - {label: POE-M -mic6, input: audio (without mic6), config: configs/poem_no_mic6.yaml, paper_mean: 5.05, paper_max: 11.79}
    - {label: POE-M, input: audio (all mics), config: configs/poem.yaml, paper_mean: 4.91, paper_max: 11.98}
