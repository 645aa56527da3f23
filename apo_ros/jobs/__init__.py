"""What the commands do, as library functions: the design workflow, offline runs and reports over bags."""
