# A frame one robot transmits: over its LEDs (led_communication_node) or, in the radio
# modes of the experiment, on the shared radio topic.

# Stamp: host time the frame was handed to the transmitter.
std_msgs/Header header
# Sender ID. On the radio topic of the "radio" mode (no visual ID) receivers ignore it.
uint32 sender
# Sequence number; the transmitter repeats its latest frame until a new one replaces it.
uint32 seq
# LED line-code base period in microseconds (0 on the radio topic).
uint32 base_period_us
# Whether the frame carries the typed task payload; false for a beacon (a step's frame 1,
# sender and seq only), whose payload is then all zero.
bool has_payload
# The typed task payload.
SwingPayload payload
# Generic bytes, empty when the frame carries only the typed payload.
uint8[] data
