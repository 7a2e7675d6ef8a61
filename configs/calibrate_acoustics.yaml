# poe-calibrate --config configs/calibrate_acoustics.yaml --data recording.h5 (docs/calibration.md)
# configs/calibrate.yaml plus the acoustic parameters, fitted at the calibrated shapes without FEM
# ("Acoustic parameters" in docs/calibration.md): the microphones' heights along the wall, the duct's
# wall loss, the wall coupling, the structure-borne level, the temperature (bounded least squares) and
# the speaker response (closed form, with the per-mic gain and ripple). acoustics.wall_loss is listed
# although a 40-sample recording does not pin it (confounded with the per-mic gain and ripple).
base: configs/sim/default.yaml
parameters: [fem.youngs_modulus, servo.tendon_offsets, servo.play, servo.channel_friction,
             acoustics.mic_height_offset, acoustics.duct_loss, acoustics.wall_loss, acoustics.structure_level,
             acoustics.temperature, acoustics.speaker_response_db]
bounds: {}
max_samples: 300
outlier_sigma: 5.0
bootstrap: 200
seed: 0
workers: 1
backend: process
name: calibrated
optimiser:
  max_nfev: 40
  diff_step: 0.03
  loss: soft_l1
  f_scale: 3.0
  xtol: 0.01
  ftol: 0.001
  marker_sigma: 0.5
  cloud_sigma: 0.5
acoustics:
  enabled: true
  ripple: true
  fmin: 200.0
  fmax: 7000.0
  max_noise_excess_db: 0.5
  noise_in_model: true      # the twin's spectra include its noise floor (expected power)
  nonlinear_samples: 40     # compared samples the nonlinear acoustic fit renders (evenly spread)
  max_nfev: 30
  diff_step: 0.02
  loss: linear
  f_scale: 3.0
  xtol: 0.001
  ftol: 0.0001
