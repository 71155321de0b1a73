# The bridge straight on the 12 V battery, no boost converter: below the battery voltage
# (plus two diode drops) the machine cannot push current, harvests nothing and makes no
# force (the dead zone). The controller reads the chain from the converter
# (/converter/chain), so this one entry changes both.
#   simulate --params-file config/dead_zone.yaml
boost_converter_node:
  ros__parameters:
    converter_enabled: false
