# The contact table with the feature kinds of issue 22 (docs/features.md, docs/contact.md): the eight rows of
# configs/contact_table.yaml with the paper's power features, then the four 12-bin-band rows (the best of that
# table) once per new feature kind (features.kind=...); the same twin, split, ablation (power rows) and scoring.
# The acoustic contrast is described for every kind (contrast_kinds: each microphone's level block).
# poe-eval --config configs/contact_table_features.yaml
task: contact_table
name: contact_table_features
out_dir: runs
seed: 0
split: trajectory             # trajectory (whole trajectories held out) | stored (the file's 80:20 split, which puts
                              # the samples of one contact episode on both sides: 98 % of test contacts have a sibling in training)
data:
  path: null                  # an existing format-v1 file; otherwise the twin config below
  sim_config: configs/sim/contact.yaml   # the default twin's physics, 3,000 samples, more contact episodes
contact_table:
  rows:
    - {label: "SVM (baseline)", config: configs/contact.yaml, overrides: [method=svm]}
    - {label: "MLP (poe)", config: configs/contact.yaml, overrides: [method=mlp]}
    - {label: "SVM, 12-bin bands", config: configs/contact.yaml, overrides: [method=svm, pool_bins=12]}
    - {label: "MLP, 12-bin bands", config: configs/contact.yaml, overrides: [method=mlp, pool_bins=12]}
    - {label: "SVM + servo residual", config: configs/contact.yaml, overrides: [method=svm, servo=residual]}
    - {label: "MLP + servo residual", config: configs/contact.yaml, overrides: [method=mlp, servo=residual]}
    - {label: "SVM + residual, 12-bin bands", config: configs/contact.yaml, overrides: [method=svm, servo=residual, pool_bins=12]}
    - {label: "MLP + residual, 12-bin bands", config: configs/contact.yaml, overrides: [method=mlp, servo=residual, pool_bins=12]}
    - {label: "SVM, 12-bin bands, transfer", config: configs/contact.yaml, overrides: [method=svm, pool_bins=12, features.kind=transfer]}
    - {label: "MLP, 12-bin bands, transfer", config: configs/contact.yaml, overrides: [method=mlp, pool_bins=12, features.kind=transfer]}
    - {label: "SVM + residual, 12-bin bands, transfer", config: configs/contact.yaml, overrides: [method=svm, servo=residual, pool_bins=12, features.kind=transfer]}
    - {label: "MLP + residual, 12-bin bands, transfer", config: configs/contact.yaml, overrides: [method=mlp, servo=residual, pool_bins=12, features.kind=transfer]}
    - {label: "SVM, 12-bin bands, transfer+coherence", config: configs/contact.yaml, overrides: [method=svm, pool_bins=12, features.kind=transfer+coherence]}
    - {label: "MLP, 12-bin bands, transfer+coherence", config: configs/contact.yaml, overrides: [method=mlp, pool_bins=12, features.kind=transfer+coherence]}
    - {label: "SVM + residual, 12-bin bands, transfer+coherence", config: configs/contact.yaml, overrides: [method=svm, servo=residual, pool_bins=12, features.kind=transfer+coherence]}
    - {label: "MLP + residual, 12-bin bands, transfer+coherence", config: configs/contact.yaml, overrides: [method=mlp, servo=residual, pool_bins=12, features.kind=transfer+coherence]}
    - {label: "SVM, 12-bin bands, relative", config: configs/contact.yaml, overrides: [method=svm, pool_bins=12, features.kind=relative]}
    - {label: "MLP, 12-bin bands, relative", config: configs/contact.yaml, overrides: [method=mlp, pool_bins=12, features.kind=relative]}
    - {label: "SVM + residual, 12-bin bands, relative", config: configs/contact.yaml, overrides: [method=svm, servo=residual, pool_bins=12, features.kind=relative]}
    - {label: "MLP + residual, 12-bin bands, relative", config: configs/contact.yaml, overrides: [method=mlp, servo=residual, pool_bins=12, features.kind=relative]}
    - {label: "SVM, 12-bin bands, power_relative", config: configs/contact.yaml, overrides: [method=svm, pool_bins=12, features.kind=power_relative]}
    - {label: "MLP, 12-bin bands, power_relative", config: configs/contact.yaml, overrides: [method=mlp, pool_bins=12, features.kind=power_relative]}
    - {label: "SVM + residual, 12-bin bands, power_relative", config: configs/contact.yaml, overrides: [method=svm, servo=residual, pool_bins=12, features.kind=power_relative]}
    - {label: "MLP + residual, 12-bin bands, power_relative", config: configs/contact.yaml, overrides: [method=mlp, servo=residual, pool_bins=12, features.kind=power_relative]}
  ablation: ["SVM + residual, 12-bin bands", "MLP + residual, 12-bin bands"]   # each retrained with one microphone's features removed
  n_bootstrap: 10000
  bootstrap_unit: trajectory  # trajectory | sample
  confidence: 0.95
  figure: true
  contrast: true              # what the audio carries about contact at a fixed servo state (no learner)
  paired_pairs:                # each new kind's best rows against the same rows with power
    - ["SVM + residual, 12-bin bands, transfer", "SVM + residual, 12-bin bands"]
    - ["MLP + residual, 12-bin bands, transfer", "MLP + residual, 12-bin bands"]
    - ["SVM + residual, 12-bin bands, transfer+coherence", "SVM + residual, 12-bin bands"]
    - ["MLP + residual, 12-bin bands, transfer+coherence", "MLP + residual, 12-bin bands"]
    - ["SVM + residual, 12-bin bands, relative", "SVM + residual, 12-bin bands"]
    - ["MLP + residual, 12-bin bands, relative", "MLP + residual, 12-bin bands"]
    - ["SVM + residual, 12-bin bands, power_relative", "SVM + residual, 12-bin bands"]
    - ["MLP + residual, 12-bin bands, power_relative", "MLP + residual, 12-bin bands"]
  contrast_kinds: [power, transfer, transfer+coherence, relative, power_relative]
