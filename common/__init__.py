"""Code shared by the ground station and the onboard agent: schema, geometry, planning."""
