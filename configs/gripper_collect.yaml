# poe-collect for a gripper of POE fingers (docs/gripper.md, "Hardware"): one Dynamixel bus with 2N
# servos, N arrays (or one multichannel interface), one camera per finger -> a gripper dataset
# (a directory: finger_<i>.h5, gripper.json, grasp.npz; data/README.md).
#   poe-collect --config configs/gripper_collect.yaml [key.sub=value ...] [--dry-run]
output: data/gripper_hardware
resume: true
force_resume: false
allow_bad_mics: false
progress: true

gripper:
  n_fingers: 3
  palm_radius: 40.0
  tilt_deg: 10.0
  servo_ids: [1, 2, 3, 4, 5, 6]   # finger i: ids 2i, 2i+1 of this list (its +x and +y tendons)

servo:                # the one bus; every finger's two limits / home positions
  port: /dev/ttyUSB0
  baudrate: 57600
  model_number: 1240
  min_positions: [1548, 1548]
  max_positions: [2548, 2548]
  home_positions: [2048, 2048]
  profile_velocity: 100
  profile_acceleration: 20
  position_tolerance: 8
  latency_timer_ms: 16.0

audio:                # one input stream: three 8-channel arrays aggregated into 24 inputs
  device: null
  sr: 16000
  input_channels: 24
  channel_maps: [[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13], [16, 17, 18, 19, 20, 21]]
  reference_channels: [6, 14, 22]  # each finger's speaker loopback
  output_devices: []  # []: finger i's speaker on output i of the input device; else one device per finger
  amplitude: 0.3
  seed: 0
  clip_s: 0.25
  background_s: 1.0
  settle_s: 0.05
  latency: high
  dtype: int16
  excitation:
    scheme: independent   # same | independent | bands | slots | mls

camera:               # finger i's clouds appear in <directory>/finger_<i>
  directory: captures
  timeout_s: 10.0

pointcloud:
  calibration: null   # or per finger below
  scale_to_mm: 1.0
calibrations: []      # e.g. [calibration/finger_0.yaml, calibration/finger_1.yaml, calibration/finger_2.yaml]

trajectory:
  samples: 1200
  steps_per_waypoint: 5
  dwell_s: 0.3
  seed: 0
