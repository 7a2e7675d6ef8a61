# poe-live: poe-live --run runs/<poem-run> --config configs/live.yaml [key=value ...]
audio:
  device: null
  sr: 16000               # replaced by the model's feature sample rate
  input_channels: 8
  channel_map: [0, 1, 2, 3, 4, 5]
  excitation: white
  amplitude: 0.3
  background_s: 1.0
  latency: low
hop_s: 0.0333333          # one shape per 1/30 s (rounded to whole FFT hops)
max_backlog: 2            # windows processed when several are ready (older ones are dropped)
duration_s: 0.0           # 0: until Ctrl-C or the window is closed
display: auto             # auto | window | headless
output: null              # headless: write frames here (npz or ply)
save_every: 1
save_format: npz
report_every_s: 2.0
