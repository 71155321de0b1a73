"""Road profiles (ISO 8608) and the graph contract shared by every package.

The road core generates profiles and publishes the elevation under the wheel; graph.py
defines topic names, message types, channel layouts and QoS for the whole simulator.
"""
