"""Transparency and stability maps: Z-width (zwidth.py) and displayed impedance (transparency.py)
of every controller against delay, run by the batch engine through the sweep runner."""
