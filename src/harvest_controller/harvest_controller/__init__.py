"""Harvest controller: roughness, state of charge and preference decide the mode."""
