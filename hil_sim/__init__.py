"""The hardware-in-the-loop simulator: drives, gantry, cable and payload, sensors
and operator, on the firmware's bus (``python -m hil_sim``)."""
