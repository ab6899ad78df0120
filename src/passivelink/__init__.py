"""passivelink: delayed bilateral teleoperation with passivity-based control.

Implements Li, Wang, Li, Kawashima, Magid, "Achieving Position Synchronization in Passive Bilateral
Teleoperation" (r-passivity, power observers eq 26-28, slave PC eq 31-32, adaptive master damping
eq 29-30) next to the classical methods (wave variables, TDPA).
"""

__version__ = "0.1.0"
