#include "rig_cmd.h"

/* ---- small string helpers (no printf: same code on AVR and host) ---- */
/* Responses stream out through hal.write in small chunks (no response-sized buffer: RAM is
 * scarce on the AVR); a response is capped at RIG_RESP_MAX - 1 characters plus the newline. */
typedef struct {
    rig_t *r;
} buf_t;

static void flush(rig_t *r)
{
    if (r->out_n) r->hal.write(r->hal.ctx, r->out, r->out_n);
    r->out_n = 0;
}

static void put_c(buf_t *b, char c)
{
    rig_t *r = b->r;
    if (r->resp_len >= RIG_RESP_MAX - 1) return;
    r->resp_len++;
    r->out[r->out_n++] = c;
    if (r->out_n == sizeof r->out) flush(r);
}

static void put_s(buf_t *b, const char *s)
{
    while (*s) put_c(b, *s++);
}

static void put_u(buf_t *b, uint32_t v)
{
    char tmp[11];
    uint8_t k = 0;
    do {
        tmp[k++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    char s[12];
    uint8_t j = 0;
    while (k) s[j++] = tmp[--k];
    s[j] = 0;
    put_s(b, s);
}

/* millihertz as a decimal: 2000000 -> "2000", 29970 -> "29.97" */
static void put_milli(buf_t *b, uint32_t v)
{
    put_u(b, v / 1000);
    uint32_t f = v % 1000;
    if (f) {
        char s[5] = {'.', (char)('0' + f / 100), (char)('0' + (f / 10) % 10), (char)('0' + f % 10), 0};
        if (s[3] == '0') s[3] = 0;
        if (s[3] == 0 && s[2] == '0') s[2] = 0;
        put_s(b, s);
    }
}

static uint8_t streq(const char *a, const char *b)
{
    while (*a && *a == *b) a++, b++;
    return *a == *b;
}

/* Unsigned decimal integer, at most max; 1 on success. */
static uint8_t parse_uint(const char *s, uint32_t max, uint32_t *out)
{
    uint32_t v = 0;
    if (!*s) return 0;
    for (; *s; s++) {
        if (*s < '0' || *s > '9') return 0;
        uint8_t d = (uint8_t)(*s - '0');
        if (d > max || v > (max - d) / 10) return 0;
        v = v * 10 + d;
    }
    *out = v;
    return 1;
}

/* Decimal with up to 3 fractional digits, in thousandths, at most 4e6 units; 1 on success. */
static uint8_t parse_milli(const char *s, uint32_t *out)
{
    uint32_t ip = 0, fp = 0;
    uint8_t nd = 0, nf = 0, dot = 0;
    for (; *s; s++) {
        if (*s == '.' && !dot) {
            dot = 1;
            continue;
        }
        if (*s < '0' || *s > '9') return 0;
        uint8_t d = (uint8_t)(*s - '0');
        if (!dot) {
            if (ip > 400000UL) return 0;
            ip = ip * 10 + d;
            nd++;
        } else {
            if (nf == 3) return 0;
            fp = fp * 10 + d;
            nf++;
        }
    }
    if (!nd && !nf) return 0;
    while (nf < 3) fp *= 10, nf++;
    *out = (uint32_t)(ip * 1000UL + fp);
    return 1;
}

static const char *const MODE_NAMES[] = {"OFF", "ON", "TONE", "FSK"};
static const char *const MODE_OUT[] = {"off", "on", "tone", "fsk"};
static const char *const FRAMING_NAMES[] = {"PAPER", "ROBUST"};
static const char *const FRAMING_OUT[] = {"paper", "robust"};

static int8_t lookup(const char *s, const char *const *names, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++)
        if (streq(s, names[i])) return (int8_t)i;
    return -1;
}

/* ---- responses ---- */
static uint8_t err(rig_t *r, const char *reason)
{
    buf_t b = {r};
    put_s(&b, "ERR ");
    put_s(&b, reason);
    r->errs++;
    return 0;
}

static void chan_line(rig_t *r, buf_t *b, uint8_t i)
{
    const rig_chan_cfg_t *c = &r->cfg.ch[i];
    put_s(b, "OK CH ");
    put_u(b, i);
    if (r->hal.pin_names) {
        put_s(b, " pin=");
        put_s(b, r->hal.pin_names[i]);
    }
    put_s(b, " mode=");
    put_s(b, MODE_OUT[c->mode]);
    put_s(b, " id=");
    put_u(b, c->id);
    put_s(b, " bits=");
    put_u(b, c->id_bits);
    put_s(b, " framing=");
    put_s(b, FRAMING_OUT[c->framing]);
    put_s(b, " f0=");
    put_milli(b, c->f0_mhz);
    put_s(b, " f1=");
    put_milli(b, c->f1_mhz);
    put_s(b, " rate=");
    put_milli(b, c->rate_mhz);
}

static uint8_t ok(rig_t *r, const char *what)
{
    buf_t b = {r};
    put_s(&b, "OK ");
    put_s(&b, what);
    return 1;
}

static const char *ee_reason(int e)
{
    switch (e) {
    case -1: return "eeprom-blank";
    case -2: return "eeprom-magic";
    case -3: return "eeprom-crc";
    default: return "eeprom-invalid";
    }
}

/* ---- commands ---- */
static uint8_t parse_channel(const char *s, int8_t *ch)
{
    uint32_t v;
    if (streq(s, "ALL")) {
        *ch = -1;
        return 1;
    }
    if (!parse_uint(s, 255, &v) || v >= RIG_NCH) return 0;
    *ch = (int8_t)v;
    return 1;
}

/* Is the key of "KEY=value" (length n) equal to name? */
static uint8_t key_is(const char *kv, uint8_t n, const char *name)
{
    for (uint8_t k = 0; k < n; k++)
        if (!name[k] || kv[k] != name[k]) return 0;
    return name[n] == 0;
}

/* Apply one key=value token to c (the token is not modified); NULL or the error reason. */
static const char *set_key(rig_chan_cfg_t *c, const char *kv)
{
    uint8_t n = 0;
    while (kv[n] && kv[n] != '=') n++;
    if (kv[n] != '=' || n == 0) return "usage";
    const char *v = kv + n + 1;
    uint32_t x;
    int8_t m;
    if (key_is(kv, n, "MODE")) {
        if ((m = lookup(v, MODE_NAMES, 4)) < 0) return "bad-value";
        c->mode = (uint8_t)m;
    } else if (key_is(kv, n, "FRAMING")) {
        if ((m = lookup(v, FRAMING_NAMES, 2)) < 0) return "bad-value";
        c->framing = (uint8_t)m;
    } else if (key_is(kv, n, "ID")) {
        if (!parse_uint(v, 65535, &x)) return "bad-value";
        c->id = (uint16_t)x;
    } else if (key_is(kv, n, "BITS")) {
        if (!parse_uint(v, 255, &x)) return "bad-value";
        c->id_bits = (uint8_t)x;
    } else if (key_is(kv, n, "F0") || key_is(kv, n, "F1") || key_is(kv, n, "RATE")) {
        if (!parse_milli(v, &x)) return "bad-value";
        if (kv[0] == 'R') c->rate_mhz = x;
        else if (kv[1] == '0') c->f0_mhz = x;
        else c->f1_mhz = x;
    } else {
        return "bad-key";
    }
    return 0;
}

#define MAX_TOK 12

uint8_t rig_execute(rig_t *r, char *line)
{
    char *tok[MAX_TOK];
    uint8_t nt = 0;
    for (char *p = line; *p; p++)
        if (*p >= 'a' && *p <= 'z') *p = (char)(*p - 'a' + 'A');
    char *p = line;
    while (*p) {
        while (*p == ' ' || *p == '\t') *p++ = 0;
        if (!*p) break;
        if (nt == MAX_TOK) return err(r, "usage");
        tok[nt++] = p;
        while (*p && *p != ' ' && *p != '\t') p++;
    }
    if (!nt) return err(r, "usage");
    r->cmds++;
    const char *c = tok[0];
    buf_t b = {r};

    if (streq(c, "PING") && nt == 1) return ok(r, "PONG");
    if (streq(c, "VERSION?") && nt == 1) {
        put_s(&b, "OK VERSION occjax-rig fw=" RIG_FW_VERSION " proto=");
        put_u(&b, RIG_PROTO_VERSION);
        put_s(&b, " mcu=");
        put_s(&b, r->hal.mcu ? r->hal.mcu : "host");
        put_s(&b, " f_cpu=");
        put_u(&b, r->hal.f_cpu);
        put_s(&b, " tick_hz=");
        put_u(&b, RIG_TICK_HZ);
        put_s(&b, " channels=");
        put_u(&b, RIG_NCH);
        return 1;
    }
    if (streq(c, "STATUS?") && nt == 1) {
        put_s(&b, "OK STATUS running=");
        put_u(&b, r->running);
        put_s(&b, " epoch=");
        put_u(&b, r->epoch);
        put_s(&b, " uptime_ms=");
        put_u(&b, r->hal.uptime_ms ? r->hal.uptime_ms(r->hal.ctx) : 0);
        put_s(&b, " cmds=");
        put_u(&b, r->cmds);
        put_s(&b, " errs=");
        put_u(&b, r->errs);
        put_s(&b, " edge_rate=");
        put_u(&b, rig_config_edge_rate(&r->cfg));
        put_s(&b, " load_pct=");
        put_u(&b, rig_config_load_pct(&r->cfg));
        put_s(&b, " max_load_pct=");
        put_u(&b, RIG_MAX_LOAD_PCT);
        put_s(&b, " autostart=");
        put_u(&b, r->cfg.autostart);
        if (r->hal.late_edges) {
            put_s(&b, " late_edges=");
            put_u(&b, r->hal.late_edges(r->hal.ctx));
        }
        if (r->hal.late_max_ticks && r->running) {
            int16_t v = r->hal.late_max_ticks(r->hal.ctx);
            put_s(&b, " max_late_ticks=");
            if (v < 0) {
                put_c(&b, '-');
                v = (int16_t)-v;
            }
            put_u(&b, (uint32_t)v);
        }
        if (r->hal.stack_free) {
            put_s(&b, " stack_free=");
            put_u(&b, r->hal.stack_free(r->hal.ctx));
        }
        put_s(&b, " boot_eeprom=");
        put_s(&b, r->boot_ee == 0 ? "loaded" : ee_reason(r->boot_ee));
        return 1;
    }
    if (streq(c, "GET") || streq(c, "CH?")) {
        int8_t ch;
        if (nt != 2) return err(r, "usage");
        if (!parse_channel(tok[1], &ch) || ch < 0) return err(r, "bad-channel");
        chan_line(r, &b, (uint8_t)ch);
        return 1;
    }
    if (streq(c, "SET")) {
        int8_t ch;
        if (nt < 3) return err(r, "usage");
        if (!parse_channel(tok[1], &ch)) return err(r, "bad-channel");
        rig_config_t tmp = r->cfg; /* all or nothing */
        for (uint8_t i = 0; i < RIG_NCH; i++) {
            if (ch >= 0 && i != (uint8_t)ch) continue;
            for (uint8_t k = 2; k < nt; k++) {
                const char *e = set_key(&tmp.ch[i], tok[k]);
                if (e) return err(r, e);
            }
        }
        const char *e = rig_config_validate(&tmp);
        if (e) return err(r, e);
        r->cfg = tmp;
        if (r->running) {
            r->epoch++;
            r->hal.apply(r->hal.ctx, &r->cfg, 1);
        }
        chan_line(r, &b, (uint8_t)(ch < 0 ? 0 : ch));
        return 1;
    }
    if (streq(c, "START") && nt == 1) {
        r->running = 1;
        r->epoch++;
        r->hal.apply(r->hal.ctx, &r->cfg, 1);
        put_s(&b, "OK START epoch=");
        put_u(&b, r->epoch);
        return 1;
    }
    if (streq(c, "STOP") && nt == 1) {
        r->running = 0;
        r->hal.apply(r->hal.ctx, &r->cfg, 0);
        return ok(r, "STOP");
    }
    if (streq(c, "AUTOSTART") && nt == 2) {
        uint32_t v;
        if (!parse_uint(tok[1], 1, &v)) return err(r, "bad-value");
        r->cfg.autostart = (uint8_t)v;
        put_s(&b, "OK AUTOSTART ");
        put_u(&b, v);
        return 1;
    }
    if (streq(c, "SAVE") && nt == 1) {
        uint8_t img[RIG_EE_SIZE];
        rig_config_serialize(&r->cfg, img);
        uint8_t c0 = img[RIG_EE_SIZE - 2], c1 = img[RIG_EE_SIZE - 1];
        if (!r->hal.ee_write || r->hal.ee_write(r->hal.ctx, img, RIG_EE_SIZE)) return err(r, "eeprom-io");
        if (!r->hal.ee_read || r->hal.ee_read(r->hal.ctx, img, RIG_EE_SIZE)) return err(r, "eeprom-io");
        /* read back: same stored CRC and the image checks out */
        uint16_t crc = rig_crc16(img, RIG_EE_SIZE - 2);
        if (img[RIG_EE_SIZE - 2] != c0 || img[RIG_EE_SIZE - 1] != c1 || (uint8_t)crc != c0 ||
            (uint8_t)(crc >> 8) != c1)
            return err(r, "eeprom-verify");
        return ok(r, "SAVE");
    }
    if (streq(c, "LOAD") && nt == 1) {
        uint8_t img[RIG_EE_SIZE];
        if (!r->hal.ee_read || r->hal.ee_read(r->hal.ctx, img, RIG_EE_SIZE)) return err(r, "eeprom-io");
        int e = rig_config_deserialize(img, &r->cfg);
        if (e) return err(r, ee_reason(e));
        if (r->running) {
            r->epoch++;
            r->hal.apply(r->hal.ctx, &r->cfg, 1);
        }
        return ok(r, "LOAD");
    }
    if (streq(c, "DEFAULTS") && nt == 1) {
        rig_config_defaults(&r->cfg);
        if (r->running) {
            r->epoch++;
            r->hal.apply(r->hal.ctx, &r->cfg, 1);
        }
        return ok(r, "DEFAULTS");
    }
    return err(r, "unknown-command");
}

void rig_init(rig_t *r, const rig_hal_t *hal)
{
    r->hal = *hal;
    r->running = 0;
    r->epoch = 0;
    r->cmds = r->errs = 0;
    r->len = r->overlong = r->binary = 0;
    r->out_n = r->resp_len = 0;
    rig_config_defaults(&r->cfg);
    uint8_t img[RIG_EE_SIZE];
    r->boot_ee = -5;
    if (r->hal.ee_read && r->hal.ee_read(r->hal.ctx, img, RIG_EE_SIZE) == 0)
        r->boot_ee = (int8_t)rig_config_deserialize(img, &r->cfg);
    r->running = r->cfg.autostart;
    if (r->running) r->epoch++;
    r->hal.apply(r->hal.ctx, &r->cfg, r->running);
}

static void respond(rig_t *r)
{
    r->out[r->out_n++] = '\n';
    flush(r);
    r->resp_len = 0;
}

void rig_feed(rig_t *r, uint8_t c)
{
    if (c == '\r' || c == '\n') {
        uint8_t bad = r->binary | r->overlong;
        if (r->binary) err(r, "binary");
        else if (r->overlong) err(r, "overlong");
        if (bad) {
            respond(r);
        } else if (r->len) {
            r->line[r->len] = 0;
            uint8_t blank = 1;
            for (uint8_t k = 0; k < r->len; k++) blank &= (r->line[k] == ' ' || r->line[k] == '\t');
            if (!blank) {
                rig_execute(r, r->line);
                respond(r);
            }
        }
        r->len = r->overlong = r->binary = 0;
        return;
    }
    if ((c < 0x20 && c != '\t') || c >= 0x7F) r->binary = 1;
    if (r->len < RIG_LINE_MAX) r->line[r->len++] = (char)c;
    else r->overlong = 1;
}

void rig_lost(rig_t *r, uint8_t info)
{
    uint8_t answered = (info & 0x80u) || r->binary || r->overlong;
    for (uint8_t k = 0; k < r->len; k++) answered |= (r->line[k] != ' ' && r->line[k] != '\t');
    uint8_t n = (uint8_t)((info & 0x7Fu) + (answered ? 1 : 0));
    r->len = r->overlong = r->binary = 0;
    while (n--) {
        err(r, "overrun");
        respond(r);
    }
}
