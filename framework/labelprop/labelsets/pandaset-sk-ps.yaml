# PandaSet in the 8 classes of L_SK∩PS (the pair sk-ps): a native set for training and
# scoring on PandaSet itself in the paper's coarse classes. Classes, the dynamic/static
# split and the raw-id map are sk-ps's (its target_map: smoke, exhaust, spray,
# reflections, rail vehicles and animals ignored). Used by the P64-trained models
# (docs/results.md, "PandaSet"; docs/decisions.md, "PandaSet models").
name: pandaset-sk-ps
from_pair: sk-ps
# raw PandaSet id written for each class in prediction files (the most common member)
write_ids: {2-wheeled: 26, pedestrian: 30, driveable-ground: 7, sidewalk: 11, other-ground: 6,
            manmade: 41, vegetation: 5, 4-wheeled: 13}
colors: {2-wheeled: [100, 230, 245], pedestrian: [255, 30, 30], driveable-ground: [255, 0, 255],
         sidewalk: [75, 0, 75], other-ground: [175, 0, 75], manmade: [255, 200, 0],
         vegetation: [0, 175, 0], 4-wheeled: [100, 150, 245]}
