"""The hardware-in-the-loop simulator process.

Not built yet: it arrives with issue 4.
"""
