"""coopmanip: modelling, simulation and robust control of cooperative manipulators."""

__version__ = "0.1.0"
