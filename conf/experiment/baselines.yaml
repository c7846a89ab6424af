# @package _global_
# Paper, "single scan vs pseudo-dense vs 3DLabelProp": the same backbone in the three pipelines.
hydra:
  sweeper:
    params:
      pipeline: labelprop,single_scan,pseudo_dense
