"""The one decorator every block uses.

``jitable`` leaves a function plain Python (the reference engine and the live nodes call it as is)
and lets Numba compile it inline when a jitted function calls it (the batch engine). So each
equation exists once.
"""

from numba.extending import register_jitable as jitable

__all__ = ["jitable"]
