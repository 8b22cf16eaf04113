"""The data model: problems, stops, frames, targets and the checks on their values."""
