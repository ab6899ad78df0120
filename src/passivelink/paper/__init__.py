"""The paper's claims, figures and the reproduction report (passivelink reproduce)."""
