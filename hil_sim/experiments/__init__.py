"""The paper's experiments E1 to E7 (SPEC 10) and our comparisons beyond them.

Every experiment runs the firmware's own ``step`` and the simulator in lockstep
in one process (``hil_sim.lockstep``): every frame is packed and checked as on
the bus, only the transport is missing, so a run is seeded and repeatable.
``python -m hil_sim.experiments`` (``make experiments``) writes results.json,
REPORT.md and one figure per experiment; ``--short`` runs a shortened version
of each for the tests.
"""
