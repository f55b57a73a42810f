# One disc of the simulated world (a robot or a landmark), for the simulated sensors.

# Robot: its number 1..N (namespace /robot<id>). Landmark: colour 0 red, 1 green, 2 blue.
uint32 id
# Centre in the world frame, metres.
float64 x
float64 y
# Disc radius, metres.
float64 radius
# Robot: world heading of its camera and LED ring, degrees counter-clockwise from +x.
float64 yaw_deg
# Robot: turntable angle, degrees 0-180 (90 faces the field's centre). Landmark: 0.
float64 turntable_deg
