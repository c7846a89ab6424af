# @package _global_
# Paper, "Influence of geometric parameters": N_s in {5, 10, 20, 40}.
hydra:
  sweeper:
    params:
      accumulator.num_scans: 5,10,20,40
