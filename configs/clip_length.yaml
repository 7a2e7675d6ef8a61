# Clip length (issue 22, docs/features.md): error against the length of the clip a feature vector is made
# from, 0.05 / 0.1 / 0.25 (the paper's, the default) / 0.5 s, for the paper's power and the best new
# features (power_relative, no drive; transfer, H1 from the drive), POE-KNN and POE-M, on one twin.
# `poe-eval --config configs/clip_length.yaml`, then `python scripts/clip_length_figure.py` (paired intervals,
# frames per length, the figure). A sweep of acoustics.clip_s, not a retuned twin: every point has the same
# shapes, servo readings, clouds and split (the acoustics draw from their own random streams); the 0.25 s point
# is the base twin itself and the others re-synthesise its audio at their length (poe.sim.resynthesize, equal
# to a full simulation of that length; no FEM per point). H1 averages 8 / 18 / 46 / 94 Welch frames
# (168 samples, hop 84) at 0.05 / 0.1 / 0.25 / 0.5 s.
task: twin_sensitivity
name: clip_length
out_dir: runs
seed: 0
data:
  path: null
  sim_config: configs/sim/default.yaml
  sim_overrides: [name=clip_sweep, n_samples=400]   # the shared 2-core machine's size (the default twin: 1,200)
  workers: 1
sensitivity:
  design: full
  points: [[0], [1], [2], [3]]
  backend: process
  workers: 1
  factors:
    - {key: acoustics.clip_s, label: clip_s, levels: [0.05, 0.1, 0.25, 0.5]}
table1:
  figure_samples: 0
  n_points: 6000
  floors: false
  bootstrap_resamples: 10000
  train_overrides: []
  claims: []
  rows:
    - {label: Position-KNN, input: servo positions, config: configs/position_knn.yaml}
    - {label: POE-KNN power, input: "audio, power (paper)", config: configs/poe_knn.yaml}
    - {label: POE-KNN power_relative, input: "audio, power re mic mean", config: configs/poe_knn_power_relative.yaml}
    - {label: POE-KNN transfer, input: "audio + drive, |H1|", config: configs/poe_knn_transfer.yaml}
    - {label: POE-M power, input: "audio, power (paper)", config: configs/poem.yaml}
    - {label: POE-M power_relative, input: "audio, power re mic mean", config: configs/poem_power_relative.yaml}
    - {label: POE-M transfer, input: "audio + drive, |H1|", config: configs/poem_transfer.yaml}
