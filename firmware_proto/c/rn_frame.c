/* rn_frame: COBS + CRC-16/CCITT-FALSE + sequence number framing. See rn_frame.h. */
#include "rn_frame.h"

#include <string.h>

#include "rn_msgs.h"

const char *rn_error_name(int result)
{
    switch (result) {
    case RN_OK: return "ok";
    case RN_NONE: return "none";
    case RN_ERR_OVERSIZE: return "oversize";
    case RN_ERR_COBS: return "cobs";
    case RN_ERR_SHORT: return "short";
    case RN_ERR_CRC: return "crc";
    case RN_ERR_UNKNOWN_CODE: return "unknown_code";
    case RN_ERR_BAD_LENGTH: return "bad_length";
    case RN_ERR_NO_SPACE: return "no_space";
    default: return "?";
    }
}

uint16_t rn_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    for (i = 0; i < len; i++) {
        int bit;
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; bit++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t rn_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap)
{
    size_t out = 1, code_at = 0, i;
    uint8_t code = 1;
    if (cap < 1) return 0;
    for (i = 0; i < len; i++) {
        if (src[i] == 0) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
            if (out > cap) return 0;
        } else {
            if (out >= cap) return 0;
            dst[out++] = src[i];
            code++;
            if (code == 0xFFu) {
                dst[code_at] = code;
                code_at = out++;
                code = 1;
                if (out > cap) return 0;
            }
        }
    }
    if (code_at >= cap) return 0;
    dst[code_at] = code;
    return out;
}

int rn_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap)
{
    size_t i = 0, o = 0;
    if (len == 0) return 0;
    for (;;) {
        uint8_t code = src[i];
        size_t end;
        if (code == 0) return -1;
        i++;
        end = i + (size_t)code - 1u;
        if (end > len) return -1;
        for (; i < end; i++) {
            if (src[i] == 0 || o >= cap) return -1;
            dst[o++] = src[i];
        }
        if (i < len) {
            if (code < 0xFFu) {
                if (o >= cap) return -1;
                dst[o++] = 0;
            }
        } else {
            break;
        }
    }
    return (int)o;
}

int rn_payload_length(uint8_t code)
{
    switch (code) {
#define RN_CASE(NAME) case RN_CAN_CODE(RN_MSGS_##NAME##_FRAME_ID): return (int)RN_MSGS_##NAME##_LENGTH;
    RN_CASE(ESTOP)
    RN_CASE(STOP)
    RN_CASE(WHEEL_CMD)
    RN_CASE(HEARTBEAT)
    RN_CASE(CLEAR_FAULT)
    RN_CASE(HELLO)
    RN_CASE(PARAM_SET)
    RN_CASE(STATUS)
    RN_CASE(VERSION_INFO)
    RN_CASE(PARAM_ACK)
    RN_CASE(WHEEL_FL)
    RN_CASE(WHEEL_FR)
    RN_CASE(WHEEL_RL)
    RN_CASE(WHEEL_RR)
    RN_CASE(WHEEL_TIME)
#undef RN_CASE
    default: return -1;
    }
}

void rn_frame_begin(rn_frame_builder_t *b, uint8_t seq)
{
    b->raw[0] = seq;
    b->len = 1;
}

int rn_frame_add(rn_frame_builder_t *b, uint8_t code, const uint8_t *payload, size_t len)
{
    int n = rn_payload_length(code);
    if (n < 0) return RN_ERR_UNKNOWN_CODE;
    if ((size_t)n != len) return RN_ERR_BAD_LENGTH;
    if (b->len + 1u + len + 2u > RN_FRAME_MAX_RAW) return RN_ERR_NO_SPACE;
    b->raw[b->len++] = code;
    memcpy(&b->raw[b->len], payload, len);
    b->len += len;
    return RN_OK;
}

int rn_frame_finish(rn_frame_builder_t *b, uint8_t *wire, size_t cap)
{
    uint16_t crc;
    size_t n;
    if (b->len < 2u) return RN_ERR_SHORT;
    if (b->len + 2u > RN_FRAME_MAX_RAW) return RN_ERR_NO_SPACE;
    crc = rn_crc16(b->raw, b->len);
    b->raw[b->len] = (uint8_t)(crc & 0xFFu);
    b->raw[b->len + 1u] = (uint8_t)(crc >> 8);
    if (cap < 1u) return RN_ERR_NO_SPACE;
    n = rn_cobs_encode(b->raw, b->len + 2u, wire, cap - 1u);
    if (n == 0) return RN_ERR_NO_SPACE;
    wire[n] = 0;
    return (int)(n + 1u);
}

int rn_frame_decode(const uint8_t *wire, size_t len, rn_frame_t *out)
{
    int raw_len;
    size_t body, i;
    uint16_t crc;
    if (len > RN_FRAME_MAX_WIRE) return RN_ERR_OVERSIZE;
    raw_len = rn_cobs_decode(wire, len, out->raw, sizeof out->raw);
    if (raw_len < 0) return RN_ERR_COBS;
    if (raw_len < 4) return RN_ERR_SHORT;
    body = (size_t)raw_len - 2u;
    crc = (uint16_t)(out->raw[body] | ((uint16_t)out->raw[body + 1u] << 8));
    if (rn_crc16(out->raw, body) != crc) return RN_ERR_CRC;
    out->seq = out->raw[0];
    out->n_msgs = 0;
    i = 1;
    while (i < body) {
        uint8_t code = out->raw[i];
        int n = rn_payload_length(code);
        if (n < 0) return RN_ERR_UNKNOWN_CODE;
        if (i + 1u + (size_t)n > body) return RN_ERR_BAD_LENGTH;
        if (out->n_msgs >= RN_FRAME_MAX_MSGS) return RN_ERR_BAD_LENGTH;
        out->msgs[out->n_msgs].code = code;
        out->msgs[out->n_msgs].len = (uint8_t)n;
        out->msgs[out->n_msgs].payload = &out->raw[i + 1u];
        out->n_msgs++;
        i += 1u + (size_t)n;
    }
    return RN_OK;
}

void rn_deframer_init(rn_deframer_t *d, bool synced)
{
    memset(d, 0, sizeof *d);
    d->synced = synced;
}

static int rn_count(rn_deframer_t *d, int result)
{
    if (result < 0 && -result <= RN_N_ERRORS) d->errors[-result - 1]++;
    if (result == RN_OK) d->frames++;
    return result;
}

int rn_deframer_push(rn_deframer_t *d, uint8_t byte, rn_frame_t *out)
{
    if (byte == 0) {
        size_t n = d->len;
        d->len = 0;
        if (!d->synced) {
            d->synced = true;
            return RN_NONE;
        }
        if (d->skipping) {
            d->skipping = false;
            return RN_NONE;
        }
        if (n == 0) return RN_NONE; /* empty frame: ignored */
        return rn_count(d, rn_frame_decode(d->buf, n, out));
    }
    if (!d->synced || d->skipping) return RN_NONE;
    if (d->len >= RN_FRAME_MAX_WIRE) {
        d->len = 0;
        d->skipping = true;
        return rn_count(d, RN_ERR_OVERSIZE);
    }
    d->buf[d->len++] = byte;
    return RN_NONE;
}
