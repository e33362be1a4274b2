"""The agent's mapping library: grids, TSDF, floor-plan maps, frontiers, semantic values
and frontier selection. Pure functions and small state classes; no processes, no I/O."""
