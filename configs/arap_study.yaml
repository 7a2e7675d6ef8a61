# The paper's simulation study: smoothed ARAP fitted to FEM-deformed twin meshes from their key points.
# `poe-eval --config configs/arap_study.yaml`
task: arap_study
name: arap_study
out_dir: runs
seed: 0
data:
  path: null
  sim_config: configs/sim/default.yaml
  sim_overrides: []
arap_study:
  lams: [0.0, 1.0e-5, 1.0e-4, 5.0e-4, 1.0e-3, 1.0e-2]
  n_samples: 60
  max_iters: 100
  tol: 0.0
  curve_samples: 12
  surface_points: 6000
