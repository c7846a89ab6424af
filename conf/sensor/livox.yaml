# Non-repetitive rosette pattern (Livox Mid-40-like), front-facing, 38.4 deg circular FOV.
name: livox
pattern: rosette
h_fov: 38.4
v_fov: [-19.2, 19.2]
points: 20000
ring_stride: 1
mount: [1.5, 0.0, 1.6]
min_range: 0.5
max_range: 200.0
range_noise: 0.02
dropout: 0.01
sweep_period: 0.1
noise_key: livox
intensity:
  scale: 255.0
  gamma: 1.0
  cos_power: 0.3
  range_decay: 150.0
  beam_gain_std: 0.0
  noise_std: 0.02
  offset: 0.0
