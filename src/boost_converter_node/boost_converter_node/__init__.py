"""Electric damper, rectifier, PWM boost converter and battery: what is really harvested."""
