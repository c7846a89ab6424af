# @package _global_
# Paper, "SLAM perturbations": dataset poses vs poses with seeded drift and jumps.
hydra:
  sweeper:
    params:
      odometry: poses,noisy_poses
