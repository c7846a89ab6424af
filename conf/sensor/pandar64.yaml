# Hesai Pandar64 (PandaSet): 64 beams, 0.167 deg spacing near the horizon.
name: pandar64
pattern: spinning
beam_blocks: [[15.0, 3.0, 5], [2.0, -6.0, 48], [-7.0, -25.0, 11]]
columns: 1800
ring_stride: 1
mount: [0.0, 0.0, 1.9]
min_range: 0.3
max_range: 200.0
range_noise: 0.02
dropout: 0.01
sweep_period: 0.1
noise_key: pandar64
intensity:
  # Calibrated reflectivity 0..255: nearly range and angle independent, saturating.
  scale: 255.0
  gamma: 0.5
  cos_power: 0.1
  range_decay: 0.0
  beam_gain_std: 0.02
  noise_std: 0.01
  offset: 0.02
