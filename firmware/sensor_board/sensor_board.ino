// lightscan sensor board: reference firmware, line protocol version 1.
//
// Hardware: Arduino Nano or Uno (ATmega328P), an nRF24L01(+) radio on SPI (CE = D9, CSN = D10,
// 3.3 V supply with a 10 uF capacitor), N_SENSORS light sensors on A0.. (a photodiode with a load
// resistor, or an LDR in a divider, each behind a 1 mm fibre tip set into the board's face),
// sensor 0 at the top-left corner, then clockwise. Library: RF24 (TMRh20). Set BOARD_ID per board.
//
// Protocol: one message per text line, "<fields> *<hh>\n", where <hh> is the CRC-8 (polynomial
// 0x07, initial value 0, not reflected, no final xor; "123456789" gives F4) of <fields> as two hex
// digits. Requests (from the controller through the base station, broadcast to every board):
//   HELLO <addr> <seq>          -> H <board> <seq> <version> <n_sensors>
//   ID <addr> <seq> W|B         -> R <board> <seq> <v0> ... <vK-1>   (white or black frame shown)
//   CD <addr> <seq> <frame>     -> R <board> <seq> <v0> ... <vK-1>   (code frame <frame> shown)
// <addr> is * (every board) or one board id; <seq> is 0..65535; readings are ADC counts 0..1023.
// A board ignores garbled requests and requests for other boards; it never sends a partial line.
// The controller computes each sensor's threshold (mean of its W and B readings), classifies the
// CD readings, decodes the Gray code, retries missing or garbled replies with a new <seq> and
// ignores replies carrying the <seq> of an earlier frame.
//
// Radio: every board listens on BROADCAST_ADDR (requests fit one 32-byte payload, sent without
// acknowledgement); replies go to REPLY_ADDR in payloads of one byte (the board id) plus up to 31
// characters of the line, acknowledged and retransmitted by the radio, so that the base station
// can put together lines from many boards at once. Boards wait BOARD_ID % 16 ms before replying
// and use different retransmit delays, so that replies to a broadcast do not keep colliding.

#include <SPI.h>
#include <RF24.h>
#include <stdlib.h>
#include <string.h>

#define PROTOCOL_VERSION 1
#define BOARD_ID 1                // 0..254, unique per board
#define N_SENSORS 4               // 4..8 (A0..A7 on a Nano, A0..A5 on an Uno)
#define SAMPLES_PER_READING 4     // ADC conversions averaged per reading
#define MAX_LINE 120
#define RADIO_CHANNEL 76
#define CHUNK 31

const uint8_t SENSOR_PINS[8] = {A0, A1, A2, A3, A4, A5, A6, A7};
const uint8_t BROADCAST_ADDR[6] = "LSCMD";
const uint8_t REPLY_ADDR[6] = "LSRPL";

RF24 radio(9, 10);
char rx[MAX_LINE + 2];
int rxLen = 0;

uint8_t crc8(const char *s, int n) {
  uint8_t crc = 0;
  for (int i = 0; i < n; i++) {
    crc ^= (uint8_t)s[i];
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
  }
  return crc;
}

bool isNumber(const char *s) {
  if (!s || !*s) return false;
  for (; *s; s++) if (*s < '0' || *s > '9') return false;
  return true;
}

// "<fields> *<hh>": cut the checksum off and return the length of <fields>, or -1 if it is wrong.
int checkLine(char *line, int len) {
  if (len < 4 || line[len - 4] != ' ' || line[len - 3] != '*') return -1;
  char hex[3] = {line[len - 2], line[len - 1], 0};
  char *end;
  long value = strtol(hex, &end, 16);
  if (*end != 0 || (uint8_t)value != crc8(line, len - 4)) return -1;
  line[len - 4] = 0;
  return len - 4;
}

unsigned int readSensor(uint8_t i) {
  unsigned long sum = 0;
  for (uint8_t k = 0; k < SAMPLES_PER_READING; k++) sum += analogRead(SENSOR_PINS[i]);
  return (unsigned int)(sum / SAMPLES_PER_READING);
}

void sendLine(const char *line, int len) {
  delay(BOARD_ID % 16);
  radio.stopListening();
  uint8_t payload[32];
  payload[0] = BOARD_ID;
  for (int pos = 0; pos < len; pos += CHUNK) {
    int n = (len - pos < CHUNK) ? len - pos : CHUNK;
    memcpy(payload + 1, line + pos, n);
    if (!radio.write(payload, n + 1)) break;  // lost: the controller asks again
  }
  radio.startListening();
}

void handleRequest(char *line, int len) {
  if (checkLine(line, len) < 0) return;
  char *kind = strtok(line, " ");
  char *addr = strtok(NULL, " ");
  char *seq = strtok(NULL, " ");
  char *arg = strtok(NULL, " ");
  if (!kind || !addr || !isNumber(seq) || strtok(NULL, " ")) return;
  if (strcmp(addr, "*") != 0 && !(isNumber(addr) && atoi(addr) == BOARD_ID)) return;
  char reply[MAX_LINE + 2];
  int k;
  if (strcmp(kind, "HELLO") == 0 && !arg) {
    k = snprintf(reply, sizeof reply, "H %d %s %d %d", BOARD_ID, seq, PROTOCOL_VERSION, N_SENSORS);
  } else if ((strcmp(kind, "ID") == 0 && arg && (strcmp(arg, "W") == 0 || strcmp(arg, "B") == 0)) ||
             (strcmp(kind, "CD") == 0 && isNumber(arg))) {
    unsigned int v[N_SENSORS];
    for (uint8_t i = 0; i < N_SENSORS; i++) v[i] = readSensor(i);  // sample first, format after
    k = snprintf(reply, sizeof reply, "R %d %s", BOARD_ID, seq);
    for (uint8_t i = 0; i < N_SENSORS; i++) k += snprintf(reply + k, sizeof reply - k, " %u", v[i]);
  } else {
    return;
  }
  k += snprintf(reply + k, sizeof reply - k, " *%02X\n", crc8(reply, k));
  sendLine(reply, k);
}

void setup() {
  radio.begin();
  radio.setChannel(RADIO_CHANNEL);
  radio.setDataRate(RF24_1MBPS);
  radio.setPALevel(RF24_PA_LOW);
  radio.enableDynamicPayloads();
  radio.enableDynamicAck();
  radio.setRetries(2 + BOARD_ID % 13, 15);
  radio.openWritingPipe(REPLY_ADDR);
  radio.openReadingPipe(1, BROADCAST_ADDR);
  radio.startListening();
}

void loop() {
  while (radio.available()) {
    char buf[33];
    uint8_t n = radio.getDynamicPayloadSize();
    if (n < 1 || n > 32) { radio.flush_rx(); rxLen = 0; continue; }
    radio.read(buf, n);
    for (uint8_t i = 0; i < n; i++) {
      if (buf[i] == '\n') {
        rx[rxLen] = 0;
        handleRequest(rx, rxLen);
        rxLen = 0;
      } else if (rxLen < MAX_LINE) {
        rx[rxLen++] = buf[i];
      } else {
        rxLen = 0;  // too long: garbled, dropped
      }
    }
  }
}
