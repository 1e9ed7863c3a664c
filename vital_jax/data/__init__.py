"""Episodes on disk (the simple format of the simulator issue; the data issue grows it)."""
