# One frame decoded from another robot's LEDs, tied to where the event camera saw it.

# Sensor time of the frame's last LED edge, microseconds, as the event camera counts it.
uint64 t_us
# Sender ID carried in the frame.
uint32 sender
# Sequence number carried in the frame.
uint32 seq
# Pixel centroid (x right, y down) of the LEDs that carried the frame.
float32 x
float32 y
# Bearing of the centroid from the optical axis in degrees, positive to the left.
float32 bearing_deg
# Decoder confidence, 0 (barely) .. 1 (clean): share of the frame's edges seen as expected.
float32 quality
# True when the frame carried a valid MAC under the pre-shared key (authenticated mode).
bool authenticated
# Whether the frame carries the typed task payload; false for a beacon (a step's frame 1,
# sender and seq only) and a bytes-only frame, whose payload is then all zero.
bool has_payload
# The typed task payload of the frame.
SwingPayload payload
# Generic bytes of the frame, empty when it carries only the typed payload.
uint8[] data
