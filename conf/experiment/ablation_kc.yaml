# @package _global_
# Paper, "Influence of geometric parameters": K_c in {5, 20, 40}.
hydra:
  sweeper:
    params:
      clusterer.num_clusters: 5,20,40
