"""The 500 Hz firmware process (estimation, control, modes, safety).

Not built yet: the cycle arrives with issue 3, the process on the bus with issue 5.
"""
