/*
 * rn_frame: the serial framing of the robotnav motor-controller protocol, for the MCU.
 *
 * C99, no malloc, no floating point. Frame layout (see firmware_proto/README.md):
 *
 *     raw  = seq(u8) { code(u8) payload(length of code) }+ crc16(u16, little-endian)
 *     wire = COBS(raw) 0x00
 *
 * CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; check value 0x29B1 for "123456789").
 * The payloads are packed and unpacked by rn_msgs.h/.c, generated from robotnav.dbc by cantools.
 * A received frame is checked in this order, like the Python host: oversize, COBS, short, CRC,
 * unknown code, bad length; a rejected frame is counted and nothing of it is used.
 */
#ifndef RN_FRAME_H
#define RN_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define RN_PROTOCOL_VERSION 1u

/* CAN: 11-bit ID = (code << 4) | node_id, node_id 0..15. */
#define RN_NODE_BITS 4u
#define RN_CAN_ID(code, node) ((uint16_t)((((unsigned)(code)) << RN_NODE_BITS) | ((unsigned)(node) & 0x0Fu)))
#define RN_CAN_CODE(can_id) ((uint8_t)(((unsigned)(can_id)) >> RN_NODE_BITS))
#define RN_CAN_NODE(can_id) ((uint8_t)(((unsigned)(can_id)) & 0x0Fu))

#define RN_FRAME_MAX_RAW 64u  /* seq + messages + crc */
#define RN_FRAME_MAX_WIRE 65u /* COBS of that, without the delimiter */
#define RN_FRAME_MAX_MSGS 16u

enum rn_result {
    RN_OK = 0,
    RN_NONE = 1, /* rn_deframer_push: no frame completed yet */
    RN_ERR_OVERSIZE = -1,
    RN_ERR_COBS = -2,
    RN_ERR_SHORT = -3,
    RN_ERR_CRC = -4,
    RN_ERR_UNKNOWN_CODE = -5,
    RN_ERR_BAD_LENGTH = -6,
    RN_ERR_NO_SPACE = -7 /* building: the frame or the output buffer is full */
};
#define RN_N_ERRORS 7

/* The name the Python side uses for an error ("crc", "cobs", ...). */
const char *rn_error_name(int result);

uint16_t rn_crc16(const uint8_t *data, size_t len);

/* COBS encode: bytes written (no delimiter), 0 if dst is too small. */
size_t rn_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap);
/* COBS decode: bytes written, or -1 if src is not valid COBS or dst is too small. */
int rn_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap);

/* Payload length of a message code (from rn_msgs.h), or -1 if the code is unknown. */
int rn_payload_length(uint8_t code);

/* Building a frame to send. */
typedef struct {
    uint8_t raw[RN_FRAME_MAX_RAW];
    size_t len;
} rn_frame_builder_t;

void rn_frame_begin(rn_frame_builder_t *b, uint8_t seq);
int rn_frame_add(rn_frame_builder_t *b, uint8_t code, const uint8_t *payload, size_t len);
/* Writes COBS + delimiter; returns the wire length, or a negative rn_result. */
int rn_frame_finish(rn_frame_builder_t *b, uint8_t *wire, size_t cap);

/* A decoded frame: views into its own raw buffer. */
typedef struct {
    uint8_t code;
    uint8_t len;
    const uint8_t *payload;
} rn_msg_view_t;

typedef struct {
    uint8_t seq;
    uint8_t n_msgs;
    rn_msg_view_t msgs[RN_FRAME_MAX_MSGS];
    uint8_t raw[RN_FRAME_MAX_RAW];
} rn_frame_t;

/* Decode one frame's wire bytes (without the 0x00 delimiter). */
int rn_frame_decode(const uint8_t *wire, size_t len, rn_frame_t *out);

/* Receiving: feed bytes one at a time (e.g. from the UART interrupt's ring buffer). */
typedef struct {
    uint8_t buf[RN_FRAME_MAX_WIRE];
    size_t len;
    bool synced;   /* false: discard up to the next delimiter (opened mid-stream) */
    bool skipping; /* inside an over-long run */
    uint32_t frames;
    uint32_t errors[RN_N_ERRORS]; /* indexed by -result - 1 */
} rn_deframer_t;

void rn_deframer_init(rn_deframer_t *d, bool synced);
/* RN_NONE, RN_OK (a frame is in *out), or a negative rn_result for a dropped frame. */
int rn_deframer_push(rn_deframer_t *d, uint8_t byte, rn_frame_t *out);

#ifdef __cplusplus
}
#endif

#endif /* RN_FRAME_H */
