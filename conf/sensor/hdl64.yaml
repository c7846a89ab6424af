# Velodyne HDL-64E as mounted on the KITTI car (SemanticKITTI-like).
name: hdl64
pattern: spinning
# [top deg, bottom deg, beams] per laser block; the HDL-64E has a dense upper
# block and a coarser lower block.
beam_blocks: [[2.0, -8.33, 32], [-8.83, -24.9, 32]]
columns: 2048
ring_stride: 1
mount: [0.0, 0.0, 1.73]
min_range: 2.5
max_range: 120.0
range_noise: 0.02
dropout: 0.01
sweep_period: 0.1
# Sensors sharing a noise_key share per-ray random draws (sk32 reuses hdl64's).
noise_key: hdl64
intensity:
  # KITTI-style remission in [0, 1]: mild incidence effect, strong per-laser gain spread.
  scale: 1.0
  gamma: 0.8
  cos_power: 0.5
  range_decay: 0.0
  beam_gain_std: 0.2
  noise_std: 0.03
  offset: 0.0
