# @package _global_
# Paper, "Influence of the backbone": KPConv (default) vs SRU-Net inside 3DLabelProp.
# Give each backbone its checkpoint: segmenter.checkpoint=...
hydra:
  sweeper:
    params:
      segmenter: kpconv,srunet
