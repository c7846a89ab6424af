# Front-facing solid-state lidar with a dense raster (PandarGT-like).
name: solid_state
pattern: raster
h_fov: 60.0
v_fov: [-15.0, 5.0]
columns: 400
rows: 120
ring_stride: 1
mount: [1.5, 0.0, 1.6]
min_range: 0.5
max_range: 150.0
range_noise: 0.02
dropout: 0.01
sweep_period: 0.1
noise_key: solid_state
intensity:
  # 0..1, gamma-compressed with a strong exponential range falloff.
  scale: 1.0
  gamma: 2.0
  cos_power: 1.0
  range_decay: 40.0
  beam_gain_std: 0.0
  noise_std: 0.05
  offset: 0.0
