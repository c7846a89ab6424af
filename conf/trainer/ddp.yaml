# Multi-GPU / multi-node data parallel: one process per device.
defaults:
  - default
  - _self_
strategy: ddp
devices: auto
