"""The crane assist firmware.

``cycle.step`` is the 500 Hz cycle as pure code (estimation, control, modes,
safety); ``service`` runs it on the bus; ``replay`` runs recorded traces through it.
"""
