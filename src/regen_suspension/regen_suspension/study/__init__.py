"""Batch studies: harvest potential, the power chain circuits and the controller comparison."""
