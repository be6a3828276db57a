"""Edges: files, figures and tables of runs. No physics or learning here."""
