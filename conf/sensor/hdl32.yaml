# Velodyne HDL-32E on the nuScenes car.
name: hdl32
pattern: spinning
beam_blocks: [[10.67, -30.67, 32]]
columns: 1800
ring_stride: 1
mount: [0.0, 0.0, 1.84]
min_range: 1.0
max_range: 100.0
range_noise: 0.02
dropout: 0.02
sweep_period: 0.1
noise_key: hdl32
intensity:
  # nuScenes-style 0..255 values, strongly incidence dependent, 1/r-like falloff.
  scale: 255.0
  gamma: 1.0
  cos_power: 1.5
  range_decay: 60.0
  beam_gain_std: 0.05
  noise_std: 0.02
  offset: 0.0
