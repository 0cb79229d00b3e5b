"""The ground station: plans the mission (mesh + cluster) and, later, runs it over Zenoh."""
