// See evlc_protocol.h. Portable C++17: compiles with g++ on a PC and for the ESP32.
#include "evlc_protocol.h"

#include <cstring>

namespace evlc {

uint32_t crc32c(const uint8_t* data, size_t len) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < len; ++i) {
    crc ^= data[i];
    for (int b = 0; b < 8; ++b) crc = (crc & 1u) ? (crc >> 1) ^ 0x82F63B78u : crc >> 1;
  }
  return crc ^ 0xFFFFFFFFu;
}

namespace {

constexpr uint32_t kK[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
    0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
    0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
    0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
    0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
    0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
    0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
    0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
    0xc67178f2};

inline uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

struct Sha256 {
  uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  uint8_t block[64];
  size_t fill = 0;
  uint64_t total = 0;

  void compress() {
    uint32_t w[64];
    for (int i = 0; i < 16; ++i)
      w[i] = uint32_t(block[4 * i]) << 24 | uint32_t(block[4 * i + 1]) << 16 |
             uint32_t(block[4 * i + 2]) << 8 | block[4 * i + 3];
    for (int i = 16; i < 64; ++i) {
      uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], k = h[7];
    for (int i = 0; i < 64; ++i) {
      uint32_t t1 = k + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + kK[i] +
                    w[i];
      uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
      k = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += k;
  }
  void update(const uint8_t* p, size_t n) {
    total += n;
    while (n--) {
      block[fill++] = *p++;
      if (fill == 64) { compress(); fill = 0; }
    }
  }
  void finish(uint8_t out[32]) {
    uint64_t bits = total * 8;
    uint8_t pad = 0x80;
    update(&pad, 1);
    uint8_t zero = 0;
    while (fill != 56) update(&zero, 1);
    for (int i = 7; i >= 0; --i) { uint8_t b = uint8_t(bits >> (8 * i)); update(&b, 1); }
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < 4; ++j) out[4 * i + j] = uint8_t(h[i] >> (24 - 8 * j));
  }
};

}  // namespace

void sha256(const uint8_t* data, size_t len, uint8_t out[32]) {
  Sha256 s;
  s.update(data, len);
  s.finish(out);
}

void hmac_sha256(const uint8_t* key, size_t key_len, const uint8_t* msg, size_t msg_len,
                 uint8_t out[32]) {
  uint8_t k[64] = {0};
  if (key_len > 64) sha256(key, key_len, k); else std::memcpy(k, key, key_len);
  uint8_t ipad[64], opad[64];
  for (int i = 0; i < 64; ++i) { ipad[i] = k[i] ^ 0x36; opad[i] = k[i] ^ 0x5c; }
  uint8_t inner[32];
  Sha256 a;
  a.update(ipad, 64);
  a.update(msg, msg_len);
  a.finish(inner);
  Sha256 b;
  b.update(opad, 64);
  b.update(inner, 32);
  b.finish(out);
}

size_t pack_frame(const FrameFields& f, uint8_t* out, size_t cap) {
  if (f.id_bytes < 1 || f.id_bytes > 4) return 0;
  if (f.id_bytes < 4 && f.sender >> (8 * f.id_bytes)) return 0;
  if (f.seq > 0xFFFFu || f.data_len > 255) return 0;
  // flags 0: a beacon (sender and seq only), a step's frame 1
  const uint8_t flags = (f.swing.present ? 1 : 0) | (f.data_len ? 2 : 0);
  if (f.swing.present &&
      (f.swing.angle_deg > 180 || f.swing.landmark_bits > 0xF || f.swing.robot_bits > 0xFFFF))
    return 0;
  const size_t need = 1 + f.id_bytes + 2 + (f.swing.present ? 4 : 0) +
                      (f.data_len ? 1 + f.data_len : 0) + (f.key ? 4 : 0) + 4;
  if (need > cap || need > kMaxFrameBytes) return 0;
  size_t n = 0;
  out[n++] = uint8_t(kProtocolVersion << 5 | (f.key ? 0x10 : 0) | flags);
  for (int i = int(f.id_bytes) - 1; i >= 0; --i) out[n++] = uint8_t(f.sender >> (8 * i));
  out[n++] = uint8_t(f.seq >> 8);
  out[n++] = uint8_t(f.seq);
  if (f.swing.present) {
    const uint32_t bits = f.swing.angle_deg << 20 | f.swing.landmark_bits << 16 | f.swing.robot_bits;
    for (int i = 3; i >= 0; --i) out[n++] = uint8_t(bits >> (8 * i));
  }
  if (f.data_len) {
    out[n++] = uint8_t(f.data_len);
    std::memcpy(out + n, f.data, f.data_len);
    n += f.data_len;
  }
  if (f.key) {
    uint8_t mac[32];
    hmac_sha256(f.key, f.key_len, out, n, mac);
    std::memcpy(out + n, mac, 4);
    n += 4;
  }
  const uint32_t crc = crc32c(out, n);
  for (int i = 3; i >= 0; --i) out[n++] = uint8_t(crc >> (8 * i));
  return n;
}

EdgePlayer::EdgePlayer(const uint8_t* frame, size_t len, uint32_t base_period_us,
                       uint32_t pulse_us)
    : frame_(frame), len_(len), period_(base_period_us),
      pulse_(pulse_us ? pulse_us : base_period_us) {}

uint32_t EdgePlayer::units_at(size_t k) const {
  if (k == 0) return kSyncUnits;
  const size_t s = k - 1;  // symbol index: 4 per byte, most significant pair first
  const uint8_t byte = frame_[s / 4];
  return kSymbolOffsetUnits + ((byte >> (6 - 2 * (s % 4))) & 3u);
}

bool EdgePlayer::next(uint64_t* t_us, uint8_t* level) {
  if (fall_pending_) {
    fall_pending_ = false;
    *t_us = t_rise_ + pulse_;
    *level = 0;
    return true;
  }
  const size_t rises = 4 * len_ + 2;  // SYNC start, then one rise ending each interval
  if (rise_ >= rises) return false;
  if (rise_ > 0) t_rise_ += uint64_t(units_at(rise_ - 1)) * period_;
  ++rise_;
  fall_pending_ = true;
  *t_us = t_rise_;
  *level = 1;
  return true;
}

uint64_t EdgePlayer::duration_us() const {
  uint64_t units = 0;
  for (size_t k = 0; k < 4 * len_ + 1; ++k) units += units_at(k);
  return units * period_;
}

}  // namespace evlc

#include <cstdio>

namespace evlc {

uint8_t crc8(const uint8_t* data, size_t len) {
  uint8_t crc = 0;
  for (size_t i = 0; i < len; ++i) {
    crc ^= data[i];
    for (int b = 0; b < 8; ++b) crc = (crc & 0x80) ? uint8_t((crc << 1) ^ 0x07) : uint8_t(crc << 1);
  }
  return crc;
}

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

bool parse_message(char* line, SerialMessage* out) {
  char* start = std::strrchr(line, '$');
  if (!start) return false;
  char* body = start + 1;
  size_t n = std::strlen(body);
  while (n && (body[n - 1] == '\r' || body[n - 1] == '\n')) body[--n] = 0;
  if (n < 3 || body[n - 3] != '*') return false;
  const int hi = hexval(body[n - 2]), lo = hexval(body[n - 1]);
  if (hi < 0 || lo < 0) return false;
  if (crc8(reinterpret_cast<const uint8_t*>(body), n - 3) != uint8_t(hi << 4 | lo)) return false;
  body[n - 3] = 0;
  char* comma = std::strchr(body, ',');
  if (!comma || comma == body) return false;
  *comma = 0;
  uint32_t seq = 0;
  for (const char* p = body; *p; ++p) {
    if (*p < '0' || *p > '9') return false;
    seq = seq * 10 + uint32_t(*p - '0');
    if (seq > 0xFFFF) return false;
  }
  char* verb = comma + 1;
  char* args = std::strchr(verb, ',');
  if (args) *args++ = 0;
  const size_t vlen = std::strlen(verb);
  if (!vlen || vlen >= sizeof out->verb) return false;
  out->seq = seq;
  std::memcpy(out->verb, verb, vlen + 1);
  out->args = args ? args : "";
  return true;
}

size_t format_message(uint32_t seq, const char* verb, const char* args, char* out, size_t cap) {
  const int body = (args && *args) ? std::snprintf(out, cap, "$%u,%s,%s", unsigned(seq), verb, args)
                                   : std::snprintf(out, cap, "$%u,%s", unsigned(seq), verb);
  if (body < 0 || size_t(body) + 4 >= cap) return 0;
  const uint8_t crc = crc8(reinterpret_cast<const uint8_t*>(out + 1), size_t(body) - 1);
  std::snprintf(out + body, cap - size_t(body), "*%02X\n", crc);
  return size_t(body) + 4;
}

size_t unhex(const char* text, size_t text_len, uint8_t* out, size_t cap) {
  if (text_len % 2 || text_len / 2 > cap) return 0;
  for (size_t i = 0; i < text_len / 2; ++i) {
    const int hi = hexval(text[2 * i]), lo = hexval(text[2 * i + 1]);
    if (hi < 0 || lo < 0) return 0;
    out[i] = uint8_t(hi << 4 | lo);
  }
  return text_len / 2;
}

// A decimal field up to the next ',' (at most 7 digits: nothing valid is longer); advances *p
// past the comma. No sign, no spaces: "-1" is refused, not read as 4294967295.
static bool decimal_field(const char** p, uint32_t* out) {
  uint32_t v = 0;
  size_t digits = 0;
  const char* s = *p;
  for (; *s >= '0' && *s <= '9'; ++s) {
    if (++digits > 7) return false;
    v = v * 10 + uint32_t(*s - '0');
  }
  if (!digits || *s != ',') return false;
  *p = s + 1;
  *out = v;
  return true;
}

size_t parse_tx(const char* args, uint8_t* frame, size_t cap, uint32_t* period_us,
                uint32_t* pulse_us) {
  if (!args) return 0;
  const char* p = args;
  uint32_t period = 0, pulse = 0;
  if (!decimal_field(&p, &period) || !decimal_field(&p, &pulse)) return 0;
  if (period < 10 || period > 1000000 || pulse < 1 || pulse >= 2 * period) return 0;
  const size_t n = unhex(p, std::strlen(p), frame, cap);  // the rest of the line, all of it
  if (!n) return 0;
  *period_us = period;
  *pulse_us = pulse;
  return n;
}

}  // namespace evlc
