"""Logs and datasets: recording, storage, loading."""

#: The training protocols (``ddouble collect --protocol``; the benchmark is not one).  Here,
#: not in :mod:`ddouble.data.protocols`, so that the command line lists them without
#: importing the simulator.
TRAINING_PROTOCOLS = ("paper", "randomized", "rigid", "rigid_wide", "semi_threshold")
