# The simulated world's truth for the simulated sensors (docs/world.md), on /world/state.
# Each robot's simulated RGB and event cameras render their own view from it.

uint8 SENSE=0
uint8 WINDOW=1

# Stamp: SENSE: the time of the RGB frame to render; WINDOW: the start of the interval whose
# events the event cameras simulate.
std_msgs/Header header
uint32 episode
uint32 step
# SENSE or WINDOW.
uint8 phase
# WINDOW: the end of the interval to simulate (exclusive).
builtin_interfaces/Time end
# Seed of this episode's sensor noise (each camera mixes in its robot's number).
uint64 seed
# Robots (id 1..N) and landmarks (colour index), every disc that blocks sight.
WorldBody[] robots
WorldBody[] landmarks
# What every robot's LEDs play during the interval (robots without an entry are dark).
LedPlay[] leds
