"""Accuracy reports: the paper's Tables 3-4 and Figs. 6-15 for any log."""
