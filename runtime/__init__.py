"""auv-hil runtime: nodes, clocks, executors, codec, recorder and CLI; knows nothing about AUVs."""

__version__ = "0.1.0"
