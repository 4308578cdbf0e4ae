"""Controllers: altitude and planar LAMPCs, attitude PID, and the agent cascade."""
