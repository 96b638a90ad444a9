/* Bounded random fuzz of the line assembler and command parser (host tier, with ASan/UBSan).
 * Inputs mix random bytes, mutated valid commands, overlong lines and stray terminators.
 * Invariants after every byte: the configuration is valid; every response is one line starting
 * "OK " or "ERR "; every terminated non-blank line gets exactly one response.
 * Usage: fuzz_cmd [iterations] [seed]. Also builds as a libFuzzer target with -DLIBFUZZER. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host_hal.h"
#include "rig_cmd.h"

static host_ctx_t H;
static rig_t R;
static unsigned long n_lines, n_ok, n_err, n_bytes, bad;

static void check_outputs(void)
{
    char *p = H.out;
    while (*p) {
        char *nl = strchr(p, '\n');
        if (!nl) {
            fprintf(stderr, "response without newline: %s\n", p);
            bad++;
            break;
        }
        if (strncmp(p, "OK ", 3) == 0) n_ok++;
        else if (strncmp(p, "ERR ", 4) == 0) n_err++;
        else {
            fprintf(stderr, "bad response: %.*s\n", (int)(nl - p), p);
            bad++;
        }
        if (nl - p >= RIG_RESP_MAX) bad++;
        p = nl + 1;
    }
    H.out_len = 0;
    H.out[0] = 0;
    H.lines = 0;
}

/* Feed a buffer; count expected responses with an independent model of line framing. */
static void feed(const uint8_t *buf, size_t n)
{
    static size_t pending; /* bytes of the current line that are not blanks */
    unsigned expected = 0;
    H.lines = 0;
    for (size_t k = 0; k < n; k++) {
        uint8_t c = buf[k];
        if (c == '\r' || c == '\n') {
            if (pending) expected++, n_lines++;
            pending = 0;
        } else if (c != ' ' && c != '\t') {
            pending++;
        }
        rig_feed(&R, c);
        n_bytes++;
    }
    if (H.lines != expected) {
        fprintf(stderr, "%u responses for %u lines\n", H.lines, expected);
        bad++;
    }
    if (rig_config_validate(&R.cfg)) {
        fprintf(stderr, "invalid config after input: %s\n", rig_config_validate(&R.cfg));
        bad++;
    }
    check_outputs();
}

static void setup(void)
{
    static int done;
    if (done) return;
    done = 1;
    rig_hal_t hal;
    host_hal(&H, &hal);
    rig_init(&R, &hal);
}

#ifdef LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    setup();
    feed(data, size);
    if (bad) abort();
    return 0;
}
#else
static const char *const SEEDS[] = {
    "SET 0 mode=fsk id=5 bits=5 framing=robust f0=2000 f1=4000 rate=20", "SET ALL rate=29.97",
    "GET 3", "STATUS?", "VERSION?", "START", "STOP", "SAVE", "LOAD", "DEFAULTS", "AUTOSTART 1",
    "SET 2 f0=100 f1=10000 rate=60", "SET 5 mode=tone f0=777.777", "PING", "SET 1 bits=16 id=65535",
};
static const char ALPHABET[] = "SETGA0123456789.=? \tmodefskidbtsrnglpaper";

static uint32_t rng_state = 1;
static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

int main(int argc, char **argv)
{
    unsigned long iters = argc > 1 ? strtoul(argv[1], 0, 10) : 200000;
    rng_state = argc > 2 ? (uint32_t)strtoul(argv[2], 0, 10) : 12345u;
    if (!rng_state) rng_state = 1;
    setup();
    uint8_t buf[512];
    for (unsigned long it = 0; it < iters; it++) {
        size_t n = 0;
        uint32_t kind = rnd() % 5;
        if (kind == 0) { /* random bytes */
            n = rnd() % 200;
            for (size_t k = 0; k < n; k++) buf[k] = (uint8_t)rnd();
        } else if (kind == 1 || kind == 2) { /* mutated seed */
            const char *s = SEEDS[rnd() % (sizeof SEEDS / sizeof SEEDS[0])];
            n = strlen(s);
            memcpy(buf, s, n);
            for (uint32_t m = rnd() % 4; m; m--) {
                size_t at = n ? rnd() % n : 0;
                switch (rnd() % 4) {
                case 0: buf[at] = (uint8_t)rnd(); break;
                case 1: buf[at] = (uint8_t)ALPHABET[rnd() % (sizeof ALPHABET - 1)]; break;
                case 2: if (n) { memmove(buf + at, buf + at + 1, n - at - 1); n--; } break;
                default: if (n < 300) { memmove(buf + at + 1, buf + at, n - at); buf[at] = (uint8_t)('0' + rnd() % 10); n++; }
                }
            }
            buf[n++] = (rnd() % 3) ? '\n' : '\r';
        } else if (kind == 3) { /* alphabet soup */
            n = rnd() % 120;
            for (size_t k = 0; k < n; k++) buf[k] = (uint8_t)ALPHABET[rnd() % (sizeof ALPHABET - 1)];
            buf[n++] = '\n';
        } else { /* overlong line */
            n = RIG_LINE_MAX - 8 + rnd() % 200;
            if (n > sizeof buf - 1) n = sizeof buf - 1;
            for (size_t k = 0; k < n; k++) buf[k] = (uint8_t)ALPHABET[rnd() % (sizeof ALPHABET - 1)];
            buf[n++] = '\n';
        }
        feed(buf, n);
        if (bad) break;
    }
    feed((const uint8_t *)"\nPING\n", 6); /* the parser still answers afterwards */
    printf("fuzz_cmd: iterations=%lu bytes=%lu lines=%lu ok=%lu err=%lu violations=%lu\n", iters, n_bytes,
           n_lines, n_ok, n_err, bad);
    return bad ? 1 : 0;
}
#endif
