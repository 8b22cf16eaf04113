"""The application: the command line, comparisons, experiments, fleets, the viewer."""
