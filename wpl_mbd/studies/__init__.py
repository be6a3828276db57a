"""Studies: many runs of one system with swapped models or parameters. Edges only."""
