# poe-live for a gripper (docs/gripper.md, "Hardware"):
#   poe-live --run runs/gripper_table/independent_transfer --config configs/gripper_live.yaml [key=value ...]
#   (--run: finger_<i>/models/poe_m per finger; --replay <gripper dataset dir>: a FAKE stream)
gripper:
  n_fingers: 3
audio:
  device: null
  sr: 16000
  input_channels: 24
  channel_maps: [[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13], [16, 17, 18, 19, 20, 21]]
  reference_channels: [6, 14, 22]
  output_devices: []
  amplitude: 0.3
  background_s: 1.0
  latency: low
  excitation:
    scheme: independent   # as the models were trained (the gripper table's condition)
hop_s: 0.0333333          # one set of meshes per 1/30 s
duration_s: 0.0           # 0: until Ctrl-C (or max_frames)
max_frames: 0
output: null              # write frame_<k>.npz here (meshes, palm, end_frame, t)
save_every: 1
report_every_s: 2.0
batch: true               # one ARAP batch for the N fingers' stateless (first) frames
warm_start: rotations     # rotations: one ShapeStream per finger | mesh: one ARAP batch from the previous meshes
stream_iters: 2           # ARAP iterations of a warm-started frame; 0: each model's poem.stream_max_iters (3)
extrapolation: damped     # rotations' extrapolation in time of a warm-started frame: linear | damped | none (docs/gripper.md)
max_backlog: 2            # windows solved per read when the loop fell behind (the newest; not for slots)
