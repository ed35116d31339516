"""The world: the arm, the stereo head and the leases that grant their use for one game."""
