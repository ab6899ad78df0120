"""`passivelink sweep` (issue 4)."""
