/* Host-tier unit tests of the portable core (built with -fsanitize=address,undefined).
 * Packets are compared with the shared vectors (vectors.h, generated from line_code.json); the
 * scheduler is compared with an independent double-precision model of the waveform spec. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host_hal.h"
#include "rig_cmd.h"
#include "rig_packet.h"
#include "rig_rx.h"
#include "rig_sched.h"
#include "vectors.h"

static int failures, checks;
#define CHECK(cond, ...)                                                                                     \
    do {                                                                                                     \
        checks++;                                                                                            \
        if (!(cond)) {                                                                                       \
            failures++;                                                                                      \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);                                             \
            fprintf(stderr, __VA_ARGS__);                                                                    \
            fputc('\n', stderr);                                                                             \
        }                                                                                                    \
    } while (0)

static int cfg_eq(const rig_config_t *a, const rig_config_t *b);

static void packet_string(uint16_t id, uint8_t bits, uint8_t framing, char *s)
{
    uint8_t pkt[RIG_PACKET_BYTES];
    uint8_t n = rig_packet_build(id, bits, framing, pkt);
    for (uint8_t k = 0; k < n; k++) s[k] = (char)('0' + rig_packet_symbol(pkt, k));
    s[n] = 0;
}

static void test_vectors(void)
{
    char s[64];
    CHECK(VEC_ID_BITS == 5, "vectors use %d-bit IDs", VEC_ID_BITS);
    for (int i = 0; i < VEC_PAPER_COUNT; i++) {
        packet_string((uint16_t)i, VEC_ID_BITS, RIG_FRAMING_PAPER, s);
        CHECK(strcmp(s, VEC_PAPER[i]) == 0, "paper id %d: core %s, vectors %s", i, s, VEC_PAPER[i]);
    }
    for (int i = 0; i < VEC_ROBUST_COUNT; i++) {
        packet_string((uint16_t)i, VEC_ID_BITS, RIG_FRAMING_ROBUST, s);
        CHECK(strcmp(s, VEC_ROBUST[i]) == 0, "robust id %d: core %s, vectors %s", i, s, VEC_ROBUST[i]);
    }
    CHECK((int)strlen(VEC_PAPER[0]) == VEC_PAPER_LENGTH && (int)strlen(VEC_ROBUST[0]) == VEC_ROBUST_LENGTH,
          "vector lengths");
}

static void test_packet_edges(void)
{
    uint8_t pkt[RIG_PACKET_BYTES];
    char s[64];
    CHECK(rig_packet_build(32, 5, 0, pkt) == 0, "id 32 does not fit 5 bits");
    CHECK(rig_packet_build(1, 0, 0, pkt) == 0, "0 bits rejected");
    CHECK(rig_packet_build(1, 17, 0, pkt) == 0, "17 bits rejected");
    CHECK(rig_packet_build(1, 5, 2, pkt) == 0, "bad framing rejected");
    CHECK(rig_packet_build(65535, 16, RIG_FRAMING_ROBUST, pkt) == RIG_PACKET_MAX, "16-bit robust length");
    packet_string(0xA5C3, 16, RIG_FRAMING_ROBUST, s);
    /* sync, then Manchester of 1010010111000011, parity of 8 ones = 0 -> 01 */
    CHECK(strcmp(s, "0001" "10011001" "01100110" "10100101" "01011010" "01") == 0, "16-bit robust: %s", s);
    packet_string(1, 1, RIG_FRAMING_PAPER, s);
    CHECK(strcmp(s, "0010") == 0, "1-bit paper: %s", s);
}

/* ---- scheduler vs a double-precision model ---- */
typedef struct {
    double t;
    int level;
} edge_t;

#define MAXE 200000
static edge_t got[RIG_NCH][MAXE], want[MAXE];
static int ngot[RIG_NCH];

static void run_sched(const rig_config_t *cfg, uint32_t t0, uint32_t t_end)
{
    static rig_sched_t s;
    rig_sched_init(&s, cfg, 0);
    rig_sched_shift(&s, t0);
    uint8_t lv = s.static_high;
    memset(ngot, 0, sizeof ngot);
    while (s.timed && (int32_t)(s.next_t - t_end) < 0) {
        lv ^= s.next_mask;
        for (int i = 0; i < RIG_NCH; i++)
            if ((s.next_mask >> i) & 1) {
                if (ngot[i] < MAXE) got[i][ngot[i]++] = (edge_t){(double)s.next_t, (lv >> i) & 1};
            }
        rig_sched_advance(&s);
        CHECK(rig_sched_levels(&s) == lv, "levels mirror the toggles");
    }
}

static int model(const rig_chan_cfg_t *c, double t0, double t_end)
{
    int n = 0, level = 0;
    if (c->mode == RIG_MODE_TONE) {
        double h = RIG_TICK_HZ / (2.0 * c->f0_mhz / 1000.0);
        for (int j = 0; t0 + j * h < t_end && n < MAXE; j++) {
            level ^= 1;
            want[n++] = (edge_t){t0 + j * h, level};
        }
        return n;
    }
    if (c->mode != RIG_MODE_FSK) return 0;
    char pkt[64];
    packet_string(c->id, c->id_bits, c->framing, pkt);
    int L = (int)strlen(pkt);
    double ts = RIG_TICK_HZ / (c->rate_mhz / 1000.0);
    for (int k = 0; t0 + k * ts < t_end; k++) {
        double b = t0 + k * ts;
        int sym = pkt[k % L] - '0';
        double h = RIG_TICK_HZ / (2.0 * (sym ? c->f1_mhz : c->f0_mhz) / 1000.0);
        if (!level && n < MAXE) want[n++] = (edge_t){b, level = 1};
        for (int j = 1; b + j * h < b + ts && b + j * h < t_end && n < MAXE; j++) {
            level ^= 1;
            want[n++] = (edge_t){b + j * h, level};
        }
    }
    return n;
}

static void test_sched_case(const char *name, const rig_config_t *cfg, uint32_t t0, double seconds)
{
    uint32_t t_end = t0 + (uint32_t)(seconds * RIG_TICK_HZ);
    run_sched(cfg, t0, t_end);
    for (int i = 0; i < RIG_NCH; i++) {
        /* model in unwrapped time: t0 may be near the 32-bit wrap */
        int n = model(&cfg->ch[i], 0.0, (double)(uint32_t)(t_end - t0));
        CHECK(n == ngot[i], "%s ch%d: %d edges, model %d", name, i, ngot[i], n);
        double worst = 0, lo = 0;
        int bad_level = 0;
        for (int k = 0; k < n && k < ngot[i]; k++) {
            double tg = (double)(uint32_t)((uint32_t)got[i][k].t - t0);
            double d = tg - want[k].t;
            if (d > worst) worst = d;
            if (d < lo) lo = d;
            bad_level += got[i][k].level != want[k].level;
        }
        /* ticks are the floor of the exact time, up to the Q16 rounding accumulated within a symbol */
        CHECK(worst < 0.1 && lo > -1.1, "%s ch%d: edges %.3f..%.3f ticks from the model", name, i, lo, worst);
        CHECK(bad_level == 0, "%s ch%d: %d levels differ from the model", name, i, bad_level);
    }
}

static void test_sched(void)
{
    rig_config_t cfg;
    rig_config_defaults(&cfg);
    test_sched_case("defaults", &cfg, 1000, 2.0);
    test_sched_case("defaults-wrap", &cfg, 0xFFFFFFFFu - 300000u, 1.0);
    for (int i = 0; i < 4; i++) {
        cfg.ch[i].framing = RIG_FRAMING_ROBUST;
        cfg.ch[i].id = (uint16_t)(7 * i + 3);
    }
    cfg.ch[0].f0_mhz = 3333333; /* odd half-periods: 300.00003 ticks */
    cfg.ch[0].f1_mhz = 9999000;
    cfg.ch[1].rate_mhz = 29970;
    cfg.ch[2].rate_mhz = 60000;
    cfg.ch[2].f0_mhz = 100000;
    cfg.ch[2].f1_mhz = 150000;
    cfg.ch[3].rate_mhz = 1000;
    cfg.ch[4].mode = RIG_MODE_OFF;
    cfg.ch[5].f0_mhz = 777777;
    cfg.ch[1].f0_mhz = 1000000;
    cfg.ch[1].f1_mhz = 1500000;
    cfg.ch[3].f0_mhz = 500000;
    cfg.ch[3].f1_mhz = 700000;
    for (int i = 0; i < RIG_NCH; i++) /* beyond the AVR load budget: a host-only stress of the arithmetic */
        CHECK(rig_chan_validate(&cfg.ch[i]) == 0, "odd config channel %d valid", i);
    test_sched_case("odd", &cfg, 5, 3.0);
}

static void test_durations(void)
{
    rig_dur_t h = rig_half_period(2000000);
    CHECK(h.ticks == 500 && h.frac == 0, "2 kHz half-period = 500 ticks");
    h = rig_half_period(3000000); /* 333.333.. ticks */
    double v = h.ticks + h.frac / 65536.0;
    CHECK(fabs(v - 1e6 / 3000.0) < 1e-5, "3 kHz half-period %.6f", v);
    rig_dur_t s = rig_symbol_period(1000);
    CHECK(s.ticks == 2000000 && s.frac == 0, "1 Hz symbol period");
}

/* ---- configuration and EEPROM image ---- */
static void test_config_image(void)
{
    rig_config_t a, b;
    uint8_t img[RIG_EE_SIZE];
    rig_config_defaults(&a);
    CHECK(rig_config_validate(&a) == 0, "defaults valid");
    a.ch[2].id = 17;
    a.ch[2].framing = RIG_FRAMING_ROBUST;
    a.ch[3].f1_mhz = 3000000;
    a.ch[3].f0_mhz = 1500000;
    a.ch[3].rate_mhz = 25000;
    a.autostart = 1;
    rig_config_serialize(&a, img);
    memset(&b, 0, sizeof b);
    CHECK(rig_config_deserialize(img, &b) == 0, "round trip");
    CHECK(cfg_eq(&a, &b), "round trip equal");
    int undetected = 0;
    for (int k = 0; k < RIG_EE_SIZE; k++)
        for (int bit = 0; bit < 8; bit++) {
            img[k] ^= (uint8_t)(1 << bit);
            rig_config_t c = b;
            if (rig_config_deserialize(img, &c) == 0) undetected++;
            CHECK(cfg_eq(&c, &b), "failed load leaves config untouched");
            img[k] ^= (uint8_t)(1 << bit);
        }
    CHECK(undetected == 0, "%d single-bit corruptions accepted", undetected);
    memset(img, 0xFF, sizeof img);
    CHECK(rig_config_deserialize(img, &b) == -1, "blank EEPROM");
    /* a valid CRC over an invalid field is still rejected */
    rig_config_serialize(&a, img);
    img[4] = 9; /* mode of channel 0 */
    uint16_t crc = rig_crc16(img, RIG_EE_SIZE - 2);
    img[RIG_EE_SIZE - 2] = (uint8_t)crc;
    img[RIG_EE_SIZE - 1] = (uint8_t)(crc >> 8);
    CHECK(rig_config_deserialize(img, &b) == -4, "invalid field rejected");
    rig_config_defaults(&a);
    /* 10000 distinct edge times x (440 + 5 x 35) + 34000 channel edges x 115 cycles of 16e6 per s */
    CHECK(rig_config_load_pct(&a) == 63, "defaults load %u%%", (unsigned)rig_config_load_pct(&a));
    CHECK(rig_config_edge_rate(&a) == 8000 + 2000, "synchronised identical channels share edges: %u",
          (unsigned)rig_config_edge_rate(&a));
    a.ch[1].f1_mhz = 3000000; /* 2 kHz / 3 kHz: grids do not nest */
    CHECK(rig_config_edge_rate(&a) == 8000 + 10000 + 2000, "non-nested pair: %u", (unsigned)rig_config_edge_rate(&a));
    a.ch[2].f1_mhz = 5000000;
    CHECK(rig_config_validate(&a) != 0 && strcmp(rig_config_validate(&a), "load") == 0, "overload rejected");
}

/* ---- command protocol ---- */
static host_ctx_t H;
static rig_t R;

static const char *cmd(const char *line)
{
    H.out_len = 0;
    H.out[0] = 0;
    for (const char *p = line; *p; p++) rig_feed(&R, (uint8_t)*p);
    rig_feed(&R, '\n');
    return H.out;
}

static int cfg_eq(const rig_config_t *a, const rig_config_t *b)
{
    for (int i = 0; i < RIG_NCH; i++) {
        const rig_chan_cfg_t *x = &a->ch[i], *y = &b->ch[i];
        if (x->mode != y->mode || x->framing != y->framing || x->id_bits != y->id_bits || x->id != y->id ||
            x->f0_mhz != y->f0_mhz || x->f1_mhz != y->f1_mhz || x->rate_mhz != y->rate_mhz)
            return 0;
    }
    return a->autostart == b->autostart;
}

static int starts(const char *s, const char *prefix) { return strncmp(s, prefix, strlen(prefix)) == 0; }

static void test_commands(void)
{
    rig_hal_t hal;
    host_hal(&H, &hal);
    rig_init(&R, &hal);
    CHECK(R.boot_ee == -1 && !R.running, "blank EEPROM at boot");
    struct {
        const char *in, *want;
    } cases[] = {
        {"PING", "OK PONG\n"},
        {"version?", "OK VERSION occjax-rig fw=" RIG_FW_VERSION " proto=1 mcu=host f_cpu=16000000 tick_hz=2000000 channels=6\n"},
        {"GET 0", "OK CH 0 pin=D2 mode=fsk id=1 bits=5 framing=paper f0=2000 f1=4000 rate=20\n"},
        {"get 5", "OK CH 5 pin=D7 mode=tone id=6 bits=5 framing=paper f0=1000 f1=4000 rate=20\n"},
        {"SET 1 id=9 framing=robust f0=1000.5 f1=2001 rate=29.97",
         "OK CH 1 pin=D3 mode=fsk id=9 bits=5 framing=robust f0=1000.5 f1=2001 rate=29.97\n"},
        {"SET 1 bits=16 id=65535", "OK CH 1 pin=D3 mode=fsk id=65535 bits=16 framing=robust f0=1000.5 f1=2001 rate=29.97\n"},
        {"SET 1 bits=5", "ERR range-id\n"},
        {"SET 1 id=3 bits=5", "OK CH 1 pin=D3 mode=fsk id=3 bits=5 framing=robust f0=1000.5 f1=2001 rate=29.97\n"},
        {"SET 6 id=1", "ERR bad-channel\n"},
        {"SET -1 id=1", "ERR bad-channel\n"},
        {"SET 0 id=32", "ERR range-id\n"},
        {"SET 0 id=99999", "ERR bad-value\n"},
        {"SET 0 f0=99.999", "ERR range-f0\n"},
        {"SET 0 f1=10000.001", "ERR range-f1\n"},
        {"SET 0 rate=0.999", "ERR range-rate\n"},
        {"SET 0 rate=60.0001", "ERR bad-value\n"},
        {"SET 0 rate=1..2", "ERR bad-value\n"},
        {"SET 0 rate=", "ERR bad-value\n"},
        {"SET 0 f0=4000", "ERR f0-equals-f1\n"},
        {"SET 0 mode=blink", "ERR bad-value\n"},
        {"SET 0 colour=red", "ERR bad-key\n"},
        {"SET 0 id", "ERR usage\n"},
        {"SET 0 =3", "ERR usage\n"},
        {"SET 0", "ERR usage\n"},
        {"SET 0 f1=9000", "ERR load\n"},
        {"SET ALL rate=30", "OK CH 0 pin=D2 mode=fsk id=1 bits=5 framing=paper f0=2000 f1=4000 rate=30\n"},
        {"SET 4 mode=off", "OK CH 4 pin=D6 mode=off id=5 bits=5 framing=paper f0=2000 f1=4000 rate=30\n"},
        {"FROB", "ERR unknown-command\n"},
        {"START 1", "ERR unknown-command\n"},
        {"START", "OK START epoch=1\n"},
        {"STOP", "OK STOP\n"},
        {"LOAD", "ERR eeprom-blank\n"},
        {"SAVE", "OK SAVE\n"},
        {"SET 2 id=30", "OK CH 2 pin=D4 mode=fsk id=30 bits=5 framing=paper f0=2000 f1=4000 rate=30\n"},
        {"LOAD", "OK LOAD\n"},
        {"GET 2", "OK CH 2 pin=D4 mode=fsk id=3 bits=5 framing=paper f0=2000 f1=4000 rate=30\n"},
        {"AUTOSTART 2", "ERR bad-value\n"},
        {"AUTOSTART 1", "OK AUTOSTART 1\n"},
        {"DEFAULTS", "OK DEFAULTS\n"},
        {"GET 1", "OK CH 1 pin=D3 mode=fsk id=2 bits=5 framing=paper f0=2000 f1=4000 rate=20\n"},
        {"  \t GET\t 3  ", "OK CH 3 pin=D5 mode=fsk id=4 bits=5 framing=paper f0=2000 f1=4000 rate=20\n"},
        {"A B C D E F G H I J K L M", "ERR usage\n"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        const char *resp = cmd(cases[k].in);
        CHECK(strcmp(resp, cases[k].want) == 0, "'%s' -> '%s', want '%s'", cases[k].in, resp, cases[k].want);
    }
    CHECK(starts(cmd("STATUS?"), "OK STATUS running=0 epoch=1 "), "status: %s", H.out);

    /* framing of the byte stream */
    rig_config_t before = R.cfg;
    H.out_len = 0;
    const char crlf[] = "PING\r\n\r\n\n   \nPING\r";
    for (const char *p = crlf; *p; p++) rig_feed(&R, (uint8_t)*p);
    CHECK(strcmp(H.out, "OK PONG\nOK PONG\n") == 0, "CR, LF, CRLF and blank lines: '%s'", H.out);
    H.out_len = 0;
    for (int k = 0; k < 5000; k++) rig_feed(&R, 'A');
    CHECK(H.out_len == 0, "no response before the terminator");
    rig_feed(&R, '\n');
    CHECK(strcmp(H.out, "ERR overlong\n") == 0, "overlong: '%s'", H.out);
    char line[RIG_LINE_MAX + 1];
    memset(line, ' ', RIG_LINE_MAX);
    memcpy(line + RIG_LINE_MAX - 4, "PING", 4);
    line[RIG_LINE_MAX] = 0;
    CHECK(strcmp(cmd(line), "OK PONG\n") == 0, "longest accepted line: '%s'", H.out);
    const uint8_t bin[] = {'S', 'E', 'T', ' ', '0', ' ', 'i', 'd', '=', '3', 0x00, 0xFF, 0x80, 0x1B};
    H.out_len = 0;
    for (size_t k = 0; k < sizeof bin; k++) rig_feed(&R, bin[k]);
    rig_feed(&R, '\n');
    CHECK(strcmp(H.out, "ERR binary\n") == 0, "binary: '%s'", H.out);
    CHECK(cfg_eq(&before, &R.cfg), "config untouched by bad input");

    /* EEPROM failures leave the config alone */
    H.ee_fail = 1;
    CHECK(strcmp(cmd("SAVE"), "ERR eeprom-io\n") == 0, "save io error");
    CHECK(strcmp(cmd("LOAD"), "ERR eeprom-io\n") == 0, "load io error");
    H.ee_fail = 0;
    H.ee[7] ^= 0x40;
    CHECK(strcmp(cmd("LOAD"), "ERR eeprom-crc\n") == 0, "corrupt EEPROM: %s", H.out);
    CHECK(cfg_eq(&before, &R.cfg), "config untouched by failed LOAD");
    H.ee[7] ^= 0x40;

    /* boot from a saved config with autostart */
    cmd("AUTOSTART 1");
    cmd("SET 0 id=21 framing=robust");
    cmd("SAVE");
    rig_config_t saved = R.cfg;
    uint8_t ee[sizeof H.ee];
    memcpy(ee, H.ee, sizeof ee);
    host_hal(&H, &hal);
    memcpy(H.ee, ee, sizeof ee);
    rig_init(&R, &hal);
    CHECK(R.boot_ee == 0 && R.running == 1 && H.last_running == 1, "autostart from EEPROM");
    CHECK(cfg_eq(&saved, &R.cfg), "boot config = saved config");
    CHECK(starts(cmd("STATUS?"), "OK STATUS running=1 epoch=1"), "status after boot: %s", H.out);
}

/* ---- receive buffer: exactly one answer per line under overrun ---- */
static uint32_t rx_rng = 12345;
static uint32_t rnd(uint32_t n)
{
    rx_rng = rx_rng * 1664525u + 1013904223u;
    return (rx_rng >> 8) % n;
}

/* Split captured output into lines; returns the count (at most max). */
static int split_lines(char *out, char **lines, int max)
{
    int n = 0;
    for (char *p = out; *p && n < max;) {
        char *nl = strchr(p, '\n');
        if (!nl) break;
        *nl = 0;
        lines[n++] = p;
        p = nl + 1;
    }
    return n;
}

/* A stream of lines (stateless commands, junk, blanks, every terminator) goes once straight into
 * rig_feed (the reference: no loss) and once through rig_rx with a consumer that is often slower
 * than the producer (bursts), with random UART error flags. Every non-blank line must get exactly
 * one answer, in order: the reference's answer, or ERR overrun when the line lost bytes. */
static void test_rx(void)
{
    static const char *const LINES[] = {
        "PING", "GET 3", "VERSION?", "FROB", "SET 9 id=1", "   ", "", "  PING  ", "get 0\t",
        "SET 0 colour=red", "AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA",
        "\x01\x02PING", "\xff\xfe", "START 1",
    };
    static const char *const TERMS[] = {"\n", "\r", "\r\n"};
    static host_ctx_t HR, HX;
    static rig_t ref, rx_rig;
    static rig_rx_t q;
    rig_hal_t hal;
    host_hal(&HR, &hal);
    rig_init(&ref, &hal);
    host_hal(&HX, &hal);
    rig_init(&rx_rig, &hal);
    rig_rx_init(&q);
    unsigned long n_lines = 0, n_same = 0, n_overrun = 0, n_err_flag = 0, bad = 0;
    for (int round = 0; round < 3000; round++) {
        uint8_t stream[4096];
        uint8_t errflag[4096];
        size_t n = 0;
        int nl = 1 + (int)rnd(40);
        for (int k = 0; k < nl; k++) {
            const char *l = LINES[rnd(sizeof LINES / sizeof LINES[0])];
            const char *t = TERMS[rnd(3)];
            for (const char *p = l; *p; p++) stream[n] = (uint8_t)*p, errflag[n++] = 0;
            for (const char *p = t; *p; p++) stream[n] = (uint8_t)*p, errflag[n++] = 0;
        }
        if (rnd(4) == 0) { /* a UART error flag on a random byte */
            errflag[rnd((uint32_t)n)] = 1;
            n_err_flag++;
        }
        /* per answered line (as the reference decides): did a UART error flag hit it? */
        uint8_t hit[512];
        int n_ans = 0;
        {
            size_t len = 0;
            uint8_t blank = 1, flag = 0;
            for (size_t k = 0; k < n; k++) {
                flag |= errflag[k];
                if (stream[k] == '\r' || stream[k] == '\n') {
                    if ((!blank || len > RIG_LINE_MAX) && n_ans < 512) hit[n_ans++] = flag;
                    len = 0, blank = 1, flag = 0;
                } else {
                    len++;
                    if (stream[k] != ' ' && stream[k] != '\t') blank = 0;
                }
            }
        }
        HR.out_len = HX.out_len = 0;
        HR.out[0] = HX.out[0] = 0;
        for (size_t k = 0; k < n; k++) rig_feed(&ref, stream[k]);
        int speed = (int)rnd(3); /* 0: consumer much slower, 1: about even, 2: faster */
        for (size_t k = 0; k < n; k++) {
            rig_rx_put(&q, stream[k], errflag[k]);
            int pops = speed == 0 ? (rnd(8) == 0 ? 1 : 0) : speed == 1 ? (int)rnd(3) : 1 + (int)rnd(3);
            if (rnd(200) == 0) pops = 300; /* the consumer catches up */
            for (int j = 0; j < pops; j++) {
                uint8_t c;
                uint8_t kind = rig_rx_get(&q, &c);
                if (kind == 1) rig_feed(&rx_rig, c);
                else if (kind == 2) rig_lost(&rx_rig, c);
                else break;
            }
            CHECK((uint8_t)(q.head - q.tail) <= RIG_RX_SIZE, "buffer count %u", (unsigned)(uint8_t)(q.head - q.tail));
        }
        for (;;) { /* drain */
            uint8_t c;
            uint8_t kind = rig_rx_get(&q, &c);
            if (kind == 1) rig_feed(&rx_rig, c);
            else if (kind == 2) rig_lost(&rx_rig, c);
            else break;
        }
        char *a[512], *b[512];
        int na = split_lines(HR.out, a, 512), nb = split_lines(HX.out, b, 512);
        CHECK(HR.out_len + 1 < sizeof HR.out && HX.out_len + 1 < sizeof HX.out, "output buffer overflow");
        if (na != nb) {
            CHECK(0, "round %d: %d answers through the buffer for %d lines", round, nb, na);
            bad++;
            continue;
        }
        CHECK(na == n_ans, "round %d: reference answered %d lines, model says %d", round, na, n_ans);
        uint8_t fits = n <= RIG_RX_SIZE && !memchr(errflag, 1, n);
        for (int k = 0; k < na; k++) {
            n_lines++;
            if (k < n_ans && hit[k])
                CHECK(!strcmp(b[k], "ERR overrun"), "round %d: a UART error in line %d, answered '%s'", round, k, b[k]);
            if (fits) CHECK(!strcmp(a[k], b[k]), "round %d: %zu bytes fit the buffer, answer %d '%s'", round, n, k, b[k]);
            if (!strcmp(a[k], b[k])) n_same++;
            else if (!strcmp(b[k], "ERR overrun")) n_overrun++;
            else {
                CHECK(0, "round %d answer %d: '%s' through the buffer, '%s' direct", round, k, b[k], a[k]);
                bad++;
            }
        }
    }
    CHECK(n_overrun > 1000 && n_same > 1000, "both regimes exercised: %lu same, %lu overrun", n_same, n_overrun);
    CHECK(ref.len == 0 && rx_rig.len == 0, "no partial line left");
    printf("test_rx: %lu answered lines, %lu as direct, %lu ERR overrun, %lu error flags, %lu bad\n", n_lines, n_same,
           n_overrun, n_err_flag, bad);
}

int main(void)
{
    test_vectors();
    test_packet_edges();
    test_durations();
    test_sched();
    test_config_image();
    test_commands();
    test_rx();
    printf("test_core: %d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
