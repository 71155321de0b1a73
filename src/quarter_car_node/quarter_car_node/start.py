"""The console script of ``quarter_car_node``: quiet on a stop while it imports.

See :mod:`regen_graph.startup`.
"""

from regen_graph.startup import entry

main = entry("quarter_car_node.node")
