// lightscan base station: reference firmware, line protocol version 1 (see ../sensor_board/sensor_board.ino).
//
// Hardware: Arduino Nano or Uno with an nRF24L01(+) radio on SPI (CE = D9, CSN = D10), on the
// controller's USB port at BAUD (8N1). It bridges protocol lines and does not interpret them:
// - a line from USB serial (a request, at most 32 characters with its newline) is broadcast to
//   every board in one payload without acknowledgement; longer lines are dropped;
// - reply payloads (first byte the board id, then up to 31 characters) are put together per
//   board in SLOTS buffers; each complete line goes to USB serial as it is (its checksum made by
//   the board). A line that overflows its buffer is dropped: the controller asks again.

#include <SPI.h>
#include <RF24.h>
#include <string.h>

#define BAUD 115200
#define MAX_LINE 120
#define RADIO_CHANNEL 76
#define SLOTS 6
#define NO_BOARD 255

const uint8_t BROADCAST_ADDR[6] = "LSCMD";
const uint8_t REPLY_ADDR[6] = "LSRPL";

RF24 radio(9, 10);
char fromHost[34];
int fromHostLen = 0;

struct Slot {
  uint8_t board;
  uint8_t len;
  unsigned long used;
  char text[MAX_LINE + 2];
};
Slot slots[SLOTS];

Slot *slotFor(uint8_t board) {
  Slot *oldest = &slots[0];
  for (int i = 0; i < SLOTS; i++) {
    if (slots[i].board == board) return &slots[i];
    if (slots[i].board == NO_BOARD || slots[i].used < oldest->used) oldest = &slots[i];
  }
  oldest->board = board;  // a free slot, or the one unused longest (its partial line is lost)
  oldest->len = 0;
  return oldest;
}

void setup() {
  Serial.begin(BAUD);
  for (int i = 0; i < SLOTS; i++) { slots[i].board = NO_BOARD; slots[i].len = 0; slots[i].used = 0; }
  radio.begin();
  radio.setChannel(RADIO_CHANNEL);
  radio.setDataRate(RF24_1MBPS);
  radio.setPALevel(RF24_PA_LOW);
  radio.enableDynamicPayloads();
  radio.enableDynamicAck();
  radio.openWritingPipe(BROADCAST_ADDR);
  radio.openReadingPipe(1, REPLY_ADDR);
  radio.startListening();
}

void loop() {
  while (Serial.available()) {
    char c = (char)Serial.read();
    if (fromHostLen < 33) fromHost[fromHostLen] = c;
    fromHostLen++;
    if (c == '\n') {
      if (fromHostLen <= 32) {
        radio.stopListening();
        radio.write(fromHost, fromHostLen, true);  // multicast: no acknowledgement from many boards
        radio.startListening();
      }
      fromHostLen = 0;
    }
  }
  while (radio.available()) {
    uint8_t payload[32];
    uint8_t n = radio.getDynamicPayloadSize();
    if (n < 2 || n > 32) { radio.flush_rx(); continue; }
    radio.read(payload, n);
    Slot *s = slotFor(payload[0]);
    s->used = millis();
    for (uint8_t i = 1; i < n; i++) {
      if (s->len >= MAX_LINE + 1) { s->len = 0; s->board = NO_BOARD; break; }
      s->text[s->len++] = (char)payload[i];
      if (payload[i] == '\n') {
        Serial.write((const uint8_t *)s->text, s->len);
        s->len = 0;
        s->board = NO_BOARD;
        break;
      }
    }
  }
}
