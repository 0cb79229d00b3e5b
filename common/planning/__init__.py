"""Pure planning algorithms over numpy arrays: meshing, coverage, allocation, tour estimates."""
