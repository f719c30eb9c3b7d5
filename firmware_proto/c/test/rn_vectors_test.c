/*
 * Runs the C codec against the shared vectors in firmware_proto/vectors/ (the Python tests read
 * the same files). Build and run (tests/test_c_codec.py does this):
 *
 *   cd firmware_proto/c
 *   gcc -std=c99 -Wall -Wextra -Werror -I. -Itest rn_frame.c rn_msgs.c \
 *       test/rn_vectors_test.c test/rn_msgs_glue.c -o /tmp/rn_vectors_test
 *   /tmp/rn_vectors_test ../vectors
 *
 * Prints one line per failure and a summary; exits 0 only if every vector passes.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rn_frame.h"
#include "rn_msgs_glue.h"

#define LINE_MAX_LEN 8192
#define MAX_FIELDS 64

static int failures = 0;
static int passed = 0;

static void fail(const char *file, int line, const char *what)
{
    printf("FAIL %s:%d: %s\n", file, line, what);
    failures++;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Parses hex ("-" is empty) into out; returns the length or -1. */
static int parse_hex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(s, "-") == 0) return 0;
    while (s[0] && s[1]) {
        int hi = hex_value(s[0]), lo = hex_value(s[1]);
        if (hi < 0 || lo < 0 || n >= cap) return -1;
        out[n++] = (uint8_t)(hi * 16 + lo);
        s += 2;
    }
    return s[0] ? -1 : (int)n;
}

static int split(char *line, char **fields)
{
    int n = 0;
    char *tok = strtok(line, " \t\r\n");
    while (tok && n < MAX_FIELDS) {
        fields[n++] = tok;
        tok = strtok(NULL, " \t\r\n");
    }
    return n;
}

static int error_by_name(const char *name)
{
    int r;
    for (r = RN_ERR_NO_SPACE; r <= RN_NONE; r++) {
        if (strcmp(rn_error_name(r), name) == 0) return r;
    }
    return 99;
}

static void check_crc(const char *file, int ln, char **f, int n)
{
    uint8_t data[512];
    int len;
    unsigned long want;
    if (n != 3 || (len = parse_hex(f[1], data, sizeof data)) < 0) {
        fail(file, ln, "malformed C line");
        return;
    }
    want = strtoul(f[2], NULL, 16);
    if (rn_crc16(data, (size_t)len) != (uint16_t)want) fail(file, ln, "crc16 differs");
    else passed++;
}

static void check_message(const char *file, int ln, char **f, int n)
{
    uint8_t payload[64];
    long long raw[MAX_FIELDS];
    int len, i, r;
    char why[128];
    if (n < 4 || (len = parse_hex(f[3], payload, sizeof payload)) < 0) {
        fail(file, ln, "malformed M line");
        return;
    }
    if (rn_payload_length((uint8_t)atoi(f[2])) != len) {
        fail(file, ln, "payload length differs from rn_payload_length");
        return;
    }
    for (i = 4; i < n; i++) raw[i - 4] = strtoll(f[i], NULL, 10);
    r = rn_glue_check(f[1], payload, (size_t)len, raw, n - 4);
    if (r != 0) {
        snprintf(why, sizeof why, "%s: pack/unpack mismatch (%d)", f[1], r);
        fail(file, ln, why);
    } else {
        passed++;
    }
}

static void check_good_frame(const char *file, int ln, char **f, int n)
{
    uint8_t wire[128], built[128], payload[64];
    int wlen, blen, i, nmsg, r;
    rn_frame_builder_t b;
    rn_frame_t fr;
    rn_deframer_t d;
    if (n < 4 || (wlen = parse_hex(f[2], wire, sizeof wire)) < 1) {
        fail(file, ln, "malformed F line");
        return;
    }
    nmsg = atoi(f[3]);
    if (n != 4 + nmsg) {
        fail(file, ln, "F line message count");
        return;
    }
    rn_frame_begin(&b, (uint8_t)atoi(f[1]));
    for (i = 0; i < nmsg; i++) {
        char *colon = strchr(f[4 + i], ':');
        int plen;
        if (!colon) { fail(file, ln, "F message field"); return; }
        *colon = 0;
        plen = parse_hex(colon + 1, payload, sizeof payload);
        if (plen < 0 || rn_frame_add(&b, (uint8_t)atoi(f[4 + i]), payload, (size_t)plen) != RN_OK) {
            fail(file, ln, "rn_frame_add refused a good message");
            return;
        }
        *colon = ':';
    }
    blen = rn_frame_finish(&b, built, sizeof built);
    if (blen != wlen || memcmp(built, wire, (size_t)wlen) != 0) {
        fail(file, ln, "encoded frame differs");
        return;
    }
    r = rn_frame_decode(wire, (size_t)wlen - 1u, &fr);
    if (r != RN_OK || fr.seq != (uint8_t)atoi(f[1]) || fr.n_msgs != nmsg) {
        fail(file, ln, "decoded frame differs");
        return;
    }
    for (i = 0; i < nmsg; i++) {
        char *colon = strchr(f[4 + i], ':');
        int plen = parse_hex(colon + 1, payload, sizeof payload);
        if (fr.msgs[i].code != (uint8_t)atoi(f[4 + i]) || fr.msgs[i].len != plen ||
            memcmp(fr.msgs[i].payload, payload, (size_t)plen) != 0) {
            fail(file, ln, "decoded message differs");
            return;
        }
    }
    rn_deframer_init(&d, true);
    r = RN_NONE;
    for (i = 0; i < wlen; i++) r = rn_deframer_push(&d, wire[i], &fr);
    if (r != RN_OK || d.frames != 1u) fail(file, ln, "deframer did not yield the frame");
    else passed++;
}

static void check_bad_frame(const char *file, int ln, char **f, int n)
{
    uint8_t wire[512];
    int wlen, r, want, i, last = RN_NONE;
    rn_frame_t fr;
    rn_deframer_t d;
    char why[160];
    if (n != 3 || (wlen = parse_hex(f[2], wire, sizeof wire)) < 1) {
        fail(file, ln, "malformed B line");
        return;
    }
    want = error_by_name(f[1]);
    rn_deframer_init(&d, true);
    for (i = 0; i < wlen; i++) {
        r = rn_deframer_push(&d, wire[i], &fr);
        if (r != RN_NONE) last = r;
    }
    r = (size_t)wlen - 1u <= RN_FRAME_MAX_WIRE ? rn_frame_decode(wire, (size_t)wlen - 1u, &fr) : RN_ERR_OVERSIZE;
    if (r != want || last != want) {
        snprintf(why, sizeof why, "expected %s, decode gave %s, deframer %s", f[1], rn_error_name(r),
                 rn_error_name(last));
        fail(file, ln, why);
    } else {
        passed++;
    }
}

static void check_stream(const char *file, int ln, char **f, int n)
{
    static uint8_t data[4096];
    char got[512] = "", piece[32];
    int len, i, r;
    rn_frame_t fr;
    rn_deframer_t d;
    if (n != 3 || (len = parse_hex(f[1], data, sizeof data)) < 0) {
        fail(file, ln, "malformed S line");
        return;
    }
    rn_deframer_init(&d, true);
    for (i = 0; i < len; i++) {
        r = rn_deframer_push(&d, data[i], &fr);
        if (r == RN_NONE) continue;
        if (r == RN_OK) snprintf(piece, sizeof piece, "%s%u", got[0] ? "," : "", (unsigned)fr.seq);
        else snprintf(piece, sizeof piece, "%s%s", got[0] ? "," : "", rn_error_name(r));
        strncat(got, piece, sizeof got - strlen(got) - 1u);
    }
    if (strcmp(got, f[2]) != 0) {
        char why[700];
        snprintf(why, sizeof why, "stream outcomes %s, expected %s", got, f[2]);
        fail(file, ln, why);
    } else {
        passed++;
    }
}

static int run_file(const char *dir, const char *name)
{
    char path[1024], line[LINE_MAX_LEN];
    char *fields[MAX_FIELDS];
    FILE *fp;
    int ln = 0;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    fp = fopen(path, "r");
    if (!fp) {
        printf("FAIL cannot open %s\n", path);
        failures++;
        return -1;
    }
    while (fgets(line, sizeof line, fp)) {
        int n;
        ln++;
        if (line[0] == '#') continue;
        n = split(line, fields);
        if (n == 0) continue;
        switch (fields[0][0]) {
        case 'C': check_crc(name, ln, fields, n); break;
        case 'M': check_message(name, ln, fields, n); break;
        case 'F': check_good_frame(name, ln, fields, n); break;
        case 'B': check_bad_frame(name, ln, fields, n); break;
        case 'S': check_stream(name, ln, fields, n); break;
        default: fail(name, ln, "unknown vector kind");
        }
    }
    fclose(fp);
    return 0;
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "firmware_proto/vectors";
    run_file(dir, "crc.txt");
    run_file(dir, "messages.txt");
    run_file(dir, "frames.txt");
    printf("protocol_version %u\n", RN_PROTOCOL_VERSION);
    printf("%d vectors passed, %d failed\n", passed, failures);
    return (failures == 0 && passed > 0) ? 0 : 1;
}
