# SemanticKITTI-32: the hdl64 scan with every other beam dropped.
defaults:
  - hdl64
  - _self_
name: sk32
ring_stride: 2
