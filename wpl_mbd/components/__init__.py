"""Components: everything that fills a slot of the co-simulation, behind one protocol."""
