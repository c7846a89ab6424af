# Passed to pytorch_lightning.Trainer as keyword arguments (any Trainer argument may be added with +trainer.KEY=...).
accelerator: auto
devices: 1
num_nodes: 1
strategy: auto
precision: 32-true
max_steps: 400000        # paper: 400k iterations on SemanticKITTI
max_epochs: -1
check_val_every_n_epoch: 1
log_every_n_steps: 50
gradient_clip_val: null
accumulate_grad_batches: 1
deterministic: false
fast_dev_run: false
enable_progress_bar: true
