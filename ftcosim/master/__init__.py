"""The co-simulation master: scenario, wiring check, system, algorithms, recording.

Knows nothing of the paper, campaigns or SSP.
"""
