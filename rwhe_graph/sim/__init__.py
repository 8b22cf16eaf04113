"""Simulation: synthetic robots, rendered images and injected faults."""
