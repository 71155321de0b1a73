"""The console script of ``road_profile_node``: quiet on a stop while it imports.

See :mod:`regen_graph.startup`.
"""

from regen_graph.startup import entry

main = entry("road_profile_node.node")
