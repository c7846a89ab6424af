# Procedural urban street scene; the same seed gives the same world and drive.
seed: 0
# Density knobs (multipliers, 0 disables the kind of object).
buildings: 1.0
vegetation: 1.0
parked: 1.0
traffic: 1.0
pedestrians: 1.0
street_furniture: 1.0
