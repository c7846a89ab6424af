# labelprop-train: train a backbone on the samples of one pipeline mode.
# train_schema holds every other key (seed, data.*, optim.*, loss.*, checkpoint.*) with its
# default: the dataclasses of labelprop/training/options.py, listed in docs/configuration.md.
# Stage groups are ConfigStore nodes named after registered implementations (see
# `labelprop-plugins`); `optional` keeps composition working while one is not installed.
defaults:
  - train_schema
  - dataset: semantickitti
  - pipeline: labelprop
  - odometry: poses
  - optional accumulator: voxel_window
  - optional propagator: radius_vote
  - optional clusterer: kmeans
  - optional densifier: subvoxel
  - optional segmenter: kpconv_small
  - fuser: network_override
  - trainer: default
  - _self_

hydra:
  run:
    dir: runs/train/${oc.env:LABELPROP_RUN_STAMP,unnamed}  # date_time.microseconds-pid-random: never shared
  sweep:
    dir: runs/train/multirun/${oc.env:LABELPROP_RUN_STAMP,unnamed}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: labelprop-train
