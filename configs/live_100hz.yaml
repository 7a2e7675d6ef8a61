# poe-live at 100 Hz (issue 27, docs/moving_twin.md "Live at 100 Hz"), e.g. on a moving-twin stream:
#   poe-live --run <short-window POE-M run> --config configs/live_100hz.yaml --replay <stream.h5> duration_s=60
audio:
  device: null
  sr: 16000               # replaced by the model's feature sample rate
  input_channels: 8
  channel_map: [0, 1, 2, 3, 4, 5]
  excitation: white
  amplitude: 0.3
  background_s: 1.0
  latency: low
  blocksize: 80           # 5 ms blocks: a window's newest sample arrives at most 5 ms before its block
hop_s: 0.01
exact_hop: true           # a window every 160 samples (100 Hz), not 168 (whole FFT hops, 95.2 Hz)
prime: true               # the first window is warm-started (no cold 25-iteration solve while windows pile up)
max_backlog: 2
duration_s: 0.0
display: headless
output: null
report_every_s: 10.0
