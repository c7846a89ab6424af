# A few steps on CPU, for smoke tests.
defaults:
  - default
  - _self_
accelerator: cpu
max_steps: 20
log_every_n_steps: 1
enable_progress_bar: false
