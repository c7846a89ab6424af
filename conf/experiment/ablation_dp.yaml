# @package _global_
# Paper, "Influence of geometric parameters": d_p in {0.10, 0.30, 0.60} m, K_c = N_s = 20.
# labelprop-infer -m experiment=ablation_dp dataset.root=... segmenter=...
hydra:
  sweeper:
    params:
      propagator.d_p: 0.1,0.3,0.6
