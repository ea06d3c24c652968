"""Engel et al. (``001_04568ab9104054c1``): the arm paper (grid, claims, paper module)."""
