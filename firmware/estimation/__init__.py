"""Estimators: cable angle, cable length, cart motion, payload acceleration and mass."""
