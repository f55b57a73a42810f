# What one robot's four LEDs play: a frame repeated back to back from `since` on.

# The robot's number 1..N.
uint32 robot
# When the LEDs started this frame (the first sync pulse), world time.
builtin_interfaces/Time since
# Line-code base period and pulse length, microseconds.
uint32 period_us
uint32 pulse_us
# The frame bytes (evlc_ros.link.frame); empty: the LEDs are dark.
uint8[] frame
