"""Exchange with other tools (a leaf, like :mod:`cemsim.viz`): universal files (UFF) for test-analysis software.

NASTRAN bulk data lives in :mod:`cemsim.structure.nastran` (a deck is a model file); the plant's matrices for
MATLAB and numpy in :mod:`cemsim.plant.saved`.
"""
