"""The console script of ``boost_converter_node``: quiet on a stop while it imports.

See :mod:`regen_graph.startup`.
"""

from regen_graph.startup import entry

main = entry("boost_converter_node.node")
