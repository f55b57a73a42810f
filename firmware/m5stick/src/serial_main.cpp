// Host-side driver for the test suite: each stdin line is parsed as a serial message and
// answered the way the sketch answers it ("$<seq>,ACK,<seq>*CC", a TX whose arguments the
// sketch refuses "$<seq>,NAK,<seq>,bad TX*CC"), or "none".
#include <cstdio>
#include <cstring>

#include "evlc_protocol.h"

int main() {
  char line[1100];
  while (std::fgets(line, sizeof line, stdin)) {
    line[std::strcspn(line, "\n")] = 0;
    evlc::SerialMessage msg;
    if (!evlc::parse_message(line, &msg)) {
      std::printf("none\n");
      continue;
    }
    char seq[8], why[40], out[1100];
    std::snprintf(seq, sizeof seq, "%u", unsigned(msg.seq));
    const char* verb = "ACK";
    const char* args = seq;
    if (!std::strcmp(msg.verb, "TX")) {
      uint8_t frame[evlc::kMaxFrameBytes];
      uint32_t period = 0, pulse = 0;
      if (!evlc::parse_tx(msg.args, frame, sizeof frame, &period, &pulse)) {
        std::snprintf(why, sizeof why, "%s,bad TX", seq);
        verb = "NAK";
        args = why;
      }
    }
    std::fputs(evlc::format_message(msg.seq, verb, args, out, sizeof out) ? out : "error\n",
               stdout);
  }
  return 0;
}
