"""Plain data: the configuration, genomes and their operators, brains, flight
paths. Nothing here imports MuJoCo or the C++ core."""
