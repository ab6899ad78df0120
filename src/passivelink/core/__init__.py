"""The ground floor: the jit decorators and Numba cache, the declared layouts, atomic file writing.

Nothing here imports anything else of passivelink; every other package may import from here.
"""
