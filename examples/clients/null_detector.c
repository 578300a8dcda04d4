/* The smallest detector that speaks Parallax's protocol (docs/protocol.md, version 1),
 * written from that page alone: it asks for grey images, reads every frame whole and
 * answers that it sees nothing. Parallax's benchmark uses it to measure what the protocol
 * itself costs a frame.
 *
 *   cc -O2 -o null_detector examples/clients/null_detector.c
 *   parallax run scenes/box_ahead_2ms.toml --detector-cmd ./null_detector
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int read_all(void *buf, size_t n) { return fread(buf, 1, n, stdin) == n; }

static uint32_t u32(const uint8_t *p) { return p[0] | p[1] << 8 | p[2] << 16 | (uint32_t)p[3] << 24; }

static void put_u16(uint8_t *p, uint16_t v) { p[0] = v; p[1] = v >> 8; }
static void put_u32(uint8_t *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = v >> (8 * i); }

/* Writes one message: header, then body. */
static void send(uint16_t type, const uint8_t *body, uint32_t len) {
    uint8_t h[8] = {'P', 'X'};
    put_u16(h + 2, type);
    put_u32(h + 4, len);
    fwrite(h, 1, 8, stdout);
    fwrite(body, 1, len, stdout);
    fflush(stdout);
}

int main(void) {
    uint8_t h[8];
    uint8_t *body = NULL;
    size_t cap = 0;
    unsigned sum = 0;
    while (read_all(h, 8)) {
        if (h[0] != 'P' || h[1] != 'X') { fprintf(stderr, "null_detector: bad magic\n"); return 1; }
        uint16_t type = h[2] | h[3] << 8;
        uint32_t len = u32(h + 4);
        if (len > cap) { body = realloc(body, len); cap = len; }
        if (len && !read_all(body, len)) return 1;
        if (type == 0x0001) { /* HELLO: answer READY, version 1, grey */
            uint8_t ready[10] = {0};
            put_u32(ready, 1);
            ready[4] = 1;
            put_u16(ready + 8, 0); /* empty name */
            send(0x0002, ready, sizeof ready);
        } else if (type == 0x0010) { /* FRAME: answer DETECTIONS, nothing seen */
            for (uint32_t i = 24; i < len; i += 4096) sum += body[i]; /* touch the pair */
            uint8_t det[16] = {0};
            memcpy(det, body, 8); /* the frame index */
            put_u32(det + 12, 0);  /* no objects */
            send(0x0011, det, sizeof det);
        } else if (type == 0x007E) { /* BYE */
            return sum == 0xFFFFFFFFu; /* keeps the reads */
        }
    }
    return 0;
}
