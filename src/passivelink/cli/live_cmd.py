"""`passivelink node`, `proxy`, `live`, `keygen` (issue 5)."""
