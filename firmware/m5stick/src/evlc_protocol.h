// evlc_protocol: the event-VLC frame encoder and line code, protocol version 1, in portable
// C++17 (no Arduino headers), shared by the M5Stick sketch and the host-side g++ test.
// The one definition of the protocol is docs/protocol.md and evlc_ros/link/*.py; this file
// must reproduce evlc_ros/link/protocol_v1_vectors.json exactly (checked by the test suite).
#pragma once

#include <cstddef>
#include <cstdint>

namespace evlc {

constexpr uint8_t kProtocolVersion = 1;
constexpr uint32_t kSyncUnits = 6;
constexpr uint32_t kSymbolOffsetUnits = 2;
constexpr size_t kMaxFrameBytes = 320;

// CRC-32C (Castagnoli, reflected 0x82F63B78, init/xorout 0xFFFFFFFF).
uint32_t crc32c(const uint8_t* data, size_t len);

// SHA-256 and HMAC-SHA256 (for the optional MAC).
void sha256(const uint8_t* data, size_t len, uint8_t out[32]);
void hmac_sha256(const uint8_t* key, size_t key_len, const uint8_t* msg, size_t msg_len,
                 uint8_t out[32]);

struct SwingPayload {
  bool present = false;
  uint32_t angle_deg = 0;      // whole degrees, 0..180
  uint32_t landmark_bits = 0;  // 4 bits
  uint32_t robot_bits = 0;     // 16 bits
};

struct FrameFields {
  uint32_t sender = 0;
  uint32_t seq = 0;
  unsigned id_bytes = 1;
  SwingPayload swing;
  const uint8_t* data = nullptr;  // generic bytes, may be null
  size_t data_len = 0;
  const uint8_t* key = nullptr;  // MAC key, null for none
  size_t key_len = 0;
};

// Frame bytes into out (capacity cap); returns the length, or 0 when a field does not fit.
size_t pack_frame(const FrameFields& f, uint8_t* out, size_t cap);

// Plays frame bytes as LED edges: call next() for each edge (time relative to the start of
// the play, level 1 = on). Every rising edge is followed by a falling one after pulse_us;
// the intervals between rising edges are SYNC then 2..5 base periods per 2-bit symbol.
class EdgePlayer {
 public:
  EdgePlayer(const uint8_t* frame, size_t len, uint32_t base_period_us, uint32_t pulse_us = 0);
  // Next edge of one play; false when the play is over (the last edge was the final fall).
  bool next(uint64_t* t_us, uint8_t* level);
  // Duration of one play from its first to its last rising edge.
  uint64_t duration_us() const;

 private:
  uint32_t units_at(size_t k) const;  // interval k (0 = SYNC) in base periods
  const uint8_t* frame_;
  size_t len_;
  uint32_t period_;
  uint32_t pulse_;
  size_t rise_ = 0;  // index of the next rising edge (0 .. 4 * len + 1)
  bool fall_pending_ = false;
  uint64_t t_rise_ = 0;
};

}  // namespace evlc

namespace evlc {

// The host <-> stick serial line protocol (docs/m5stick.md, evlc_ros/hw/m5stick_proto.py):
// "$<seq>,<verb>[,<arg>...]*<crc8 hex>\n", CRC-8/SMBUS over the bytes between '$' and '*'.
uint8_t crc8(const uint8_t* data, size_t len);

struct SerialMessage {
  uint32_t seq = 0;
  char verb[8] = {0};
  const char* args = nullptr;  // points into the parsed line: "a,b,c" (may be empty)
};

// Parses one line (without the newline) in place; false when it holds no valid message
// (banner, noise, bad checksum).
bool parse_message(char* line, SerialMessage* out);

// Formats "$<seq>,<verb>[,<args>]*<crc>\n" into out (capacity cap); returns its length or 0.
size_t format_message(uint32_t seq, const char* verb, const char* args, char* out, size_t cap);

// Hex text to bytes; returns the byte count, or 0 on a bad digit or overflow.
size_t unhex(const char* text, size_t text_len, uint8_t* out, size_t cap);

// The arguments of a TX, "<period_us>,<pulse_us>,<frame hex>", by the host's rules
// (m5stick_proto.parse_tx): decimal digits only, 10 <= period <= 1000000, 1 <= pulse <
// 2 * period, a non-empty frame of whole bytes that fits cap, nothing after it. Returns the
// frame's length, or 0 when the arguments are refused.
size_t parse_tx(const char* args, uint8_t* frame, size_t cap, uint32_t* period_us,
                uint32_t* pulse_us);

}  // namespace evlc
