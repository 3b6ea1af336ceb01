"""The paper's 1-D point robot (eqs 7-9) and its figures 2-4."""
