"""The console scripts of ``regen_suspension`` (quiet on a stop while they import).

See :mod:`regen_graph.startup`; ``simulate`` ends with 130 as on a later stop.
"""

from regen_graph.startup import entry

simulate = entry("regen_suspension.simulate", stopped_code=130)
summary = entry("regen_suspension.summary")
study = entry("regen_suspension.study.cli", stopped_code=130)
record = entry("regen_suspension.record")
replay = entry("regen_suspension.replay")
rerun_bridge = entry("regen_suspension.rerun_bridge")
benchmark = entry("regen_suspension.benchmark", stopped_code=130)
