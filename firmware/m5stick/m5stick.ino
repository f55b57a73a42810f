// evlc_ros M5StickC firmware: plays event-VLC frames on four LEDs, as the host commands over
// USB serial (docs/m5stick.md). The line code and the serial framing are the portable C++ in
// src/ (built and checked against the protocol's test vectors by the host test suite).
//
// LEDs: four GPIOs driven together (one per side of the robot, 90 degrees apart). The edge
// schedule is played from a hardware timer so the timing does not depend on loop().
#include <M5StickC.h>

#include "src/evlc_protocol.h"

static const int kLedPins[4] = {26, 0, 32, 33};  // front, left, back, right (Grove/HAT pins)
static const uint32_t kHeartbeatTimeoutMs = 1000;  // LEDs off when the host goes silent

static uint8_t g_frame[evlc::kMaxFrameBytes];
static size_t g_frame_len = 0;
static uint32_t g_period_us = 100, g_pulse_us = 100;
static volatile bool g_playing = false;
static uint32_t g_last_rx_ms = 0;
static char g_line[1100];
static size_t g_line_len = 0;
static hw_timer_t* g_timer = nullptr;
static evlc::EdgePlayer* g_player = nullptr;
static uint64_t g_play_t0 = 0;
// A TX that arrives while a frame plays waits here for the current frame's next rising edge,
// which becomes the new frame's SYNC start: receivers see a whole last symbol, then the SYNC.
static uint8_t g_pending[evlc::kMaxFrameBytes];
static size_t g_pending_len = 0;
static uint32_t g_pending_period_us = 100, g_pending_pulse_us = 100;
static volatile bool g_has_pending = false;

static void set_leds(bool on) {
  for (int pin : kLedPins) digitalWrite(pin, on ? HIGH : LOW);
}

// Timer: each alarm applies the edge that is due, then arms the next one. A frame repeats
// back to back: a play's first rising edge (and its fall) are the previous play's last ones.
static uint64_t g_next_t = 0;
static uint8_t g_next_level = 0;

static void IRAM_ATTR on_timer() {
  if (!g_playing || !g_player) {
    set_leds(false);
    return;
  }
  set_leds(g_next_level != 0);
  uint64_t t;
  uint8_t level;
  if (!g_player->next(&t, &level)) {
    g_play_t0 += g_player->duration_us();
    *g_player = evlc::EdgePlayer(g_frame, g_frame_len, g_period_us, g_pulse_us);
    g_player->next(&t, &level);  // rise at 0: already played as the last rise
    g_player->next(&t, &level);  // its fall: already played
    g_player->next(&t, &level);  // the end of SYNC
  }
  if (level && g_has_pending) {
    // Switch at this rising edge: the new frame's first rise is due when this one was.
    g_play_t0 += t;
    memcpy(g_frame, g_pending, g_pending_len);
    g_frame_len = g_pending_len;
    g_period_us = g_pending_period_us;
    g_pulse_us = g_pending_pulse_us;
    g_has_pending = false;
    *g_player = evlc::EdgePlayer(g_frame, g_frame_len, g_period_us, g_pulse_us);
    g_player->next(&t, &level);  // its first rise, at 0
  }
  g_next_t = g_play_t0 + t;
  g_next_level = level;
  timerAlarmWrite(g_timer, g_next_t, false);
  timerAlarmEnable(g_timer);
}

static void reply(uint32_t seq, const char* verb, const char* args) {
  char out[160];
  if (evlc::format_message(seq, verb, args, out, sizeof out)) Serial.print(out);
}

static void handle(char* line) {
  evlc::SerialMessage msg;
  if (!evlc::parse_message(line, &msg)) return;  // banners, noise, bad checksums
  char seq[8];
  snprintf(seq, sizeof seq, "%u", unsigned(msg.seq));
  if (!strcmp(msg.verb, "TX")) {
    // The host's rules (evlc::parse_tx): a refused TX is NAKed and, like any refused
    // command, does not count as the host being alive (a host stuck on NAKs goes dark).
    uint8_t frame[evlc::kMaxFrameBytes];
    uint32_t period = 0, pulse = 0;
    const size_t n = evlc::parse_tx(msg.args, frame, sizeof frame, &period, &pulse);
    if (!n) {
      char why[40];
      snprintf(why, sizeof why, "%s,bad TX", seq);
      reply(msg.seq, "NAK", why);
      return;
    }
    g_last_rx_ms = millis();
    noInterrupts();
    if (g_playing && g_player) {  // the timer switches at the current frame's next rise
      memcpy(g_pending, frame, n);
      g_pending_len = n;
      g_pending_period_us = period;
      g_pending_pulse_us = pulse;
      g_has_pending = true;
      interrupts();
      reply(msg.seq, "ACK", seq);
      return;
    }
    memcpy(g_frame, frame, n);
    g_frame_len = n;
    g_period_us = period;
    g_pulse_us = pulse;
    static evlc::EdgePlayer player(g_frame, 0, 100);
    player = evlc::EdgePlayer(g_frame, g_frame_len, g_period_us, g_pulse_us);
    g_player = &player;
    g_play_t0 = timerRead(g_timer) + 100;
    uint64_t t;
    g_player->next(&t, &g_next_level);  // the first rising edge, due at g_play_t0
    g_next_t = g_play_t0 + t;
    g_playing = true;
    interrupts();
    timerAlarmWrite(g_timer, g_next_t, false);
    timerAlarmEnable(g_timer);
  } else if (!strcmp(msg.verb, "OFF")) {
    g_playing = false;
    g_has_pending = false;
    set_leds(false);
  } else if (!strcmp(msg.verb, "HELLO")) {
    reply(0, "STATE", g_playing ? "1,1,0" : "1,0,0");
  } else if (strcmp(msg.verb, "HB")) {
    char why[40];
    snprintf(why, sizeof why, "%s,unknown verb", seq);
    reply(msg.seq, "NAK", why);
    return;
  }
  g_last_rx_ms = millis();
  reply(msg.seq, "ACK", seq);
}

void setup() {
  M5.begin();
  Serial.begin(115200);
  for (int pin : kLedPins) pinMode(pin, OUTPUT);
  set_leds(false);
  g_timer = timerBegin(0, 80, true);  // 80 MHz / 80: one tick per microsecond
  timerAttachInterrupt(g_timer, &on_timer, true);
  Serial.println("evlc m5stick firmware, protocol 1");
}

void loop() {
  while (Serial.available()) {
    const char c = char(Serial.read());
    if (c == '\n') {
      g_line[g_line_len] = 0;
      handle(g_line);
      g_line_len = 0;
    } else if (g_line_len + 1 < sizeof g_line) {
      g_line[g_line_len++] = c;
    } else {
      g_line_len = 0;  // an overlong line is noise
    }
  }
  if (g_playing && millis() - g_last_rx_ms > kHeartbeatTimeoutMs) {
    g_playing = false;  // the host went silent: dark, so a stale state is never sent
    g_has_pending = false;  // nor a stale frame, at the next TX's first rising edge
    set_leds(false);
  }
}
