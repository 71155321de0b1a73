"""The console script of ``harvest_controller``: quiet on a stop while it imports.

See :mod:`regen_graph.startup`.
"""

from regen_graph.startup import entry

main = entry("harvest_controller.node")
