#include "rig_config.h"

void rig_config_defaults(rig_config_t *cfg)
{
    static const uint16_t ids[RIG_NCH] = {1, 2, 3, 4, 5, 6};
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        rig_chan_cfg_t *c = &cfg->ch[i];
        c->mode = RIG_MODE_FSK;
        c->framing = RIG_FRAMING_PAPER;
        c->id_bits = 5;
        c->id = ids[i];
        c->f0_mhz = 2000000UL; /* paper: 2 kHz / 4 kHz, 20 symbols/s */
        c->f1_mhz = 4000000UL;
        c->rate_mhz = 20000UL;
    }
    cfg->ch[4].mode = RIG_MODE_ON;   /* unmodulated illumination */
    cfg->ch[5].mode = RIG_MODE_TONE; /* Luxapose-style beacon */
    cfg->ch[5].f0_mhz = 1000000UL;
    cfg->autostart = 0;
}

static int in_range(uint32_t v, uint32_t lo, uint32_t hi) { return v >= lo && v <= hi; }

const char *rig_chan_validate(const rig_chan_cfg_t *c)
{
    if (c->mode > RIG_MODE_FSK) return "mode";
    if (c->framing > RIG_FRAMING_ROBUST) return "framing";
    if (c->id_bits < 1 || c->id_bits > RIG_MAX_ID_BITS) return "range-bits";
    if (c->id_bits < 16 && c->id >= (1UL << c->id_bits)) return "range-id";
    if (!in_range(c->f0_mhz, RIG_F_MIN_MHZ, RIG_F_MAX_MHZ)) return "range-f0";
    if (!in_range(c->f1_mhz, RIG_F_MIN_MHZ, RIG_F_MAX_MHZ)) return "range-f1";
    if (!in_range(c->rate_mhz, RIG_RATE_MIN_MHZ, RIG_RATE_MAX_MHZ)) return "range-rate";
    if (c->mode == RIG_MODE_FSK && c->f0_mhz == c->f1_mhz) return "f0-equals-f1";
    return 0;
}

/* Distinct edge times per second of one channel (mHz units of edges/s). Channels with identical
 * timing parameters start together and restart at the same boundaries, so they share edge times:
 * a group costs once, 2 max(f0, f1) when one subcarrier is a multiple of the other (the slower
 * grid is a subset of the faster), else 2 (f0 + f1). */
static uint32_t chan_events(const rig_chan_cfg_t *c)
{
    if (c->mode == RIG_MODE_TONE) return 2 * c->f0_mhz;
    if (c->mode != RIG_MODE_FSK) return 0;
    uint32_t hi = c->f0_mhz > c->f1_mhz ? c->f0_mhz : c->f1_mhz;
    uint32_t lo = c->f0_mhz > c->f1_mhz ? c->f1_mhz : c->f0_mhz;
    return (hi % lo == 0) ? 2 * hi : 2 * (hi + lo);
}

static uint8_t same_timing(const rig_chan_cfg_t *a, const rig_chan_cfg_t *b)
{
    if (a->mode != b->mode) return 0;
    if (a->mode == RIG_MODE_TONE) return a->f0_mhz == b->f0_mhz;
    return a->mode == RIG_MODE_FSK && a->f0_mhz == b->f0_mhz && a->f1_mhz == b->f1_mhz && a->rate_mhz == b->rate_mhz;
}

uint32_t rig_config_edge_rate(const rig_config_t *cfg)
{
    uint32_t total_mhz = 0;
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        uint8_t dup = 0;
        for (uint8_t j = 0; j < i && !dup; j++) dup = same_timing(&cfg->ch[i], &cfg->ch[j]);
        if (!dup) total_mhz += chan_events(&cfg->ch[i]);
    }
    return (total_mhz + 999) / 1000;
}

uint32_t rig_config_channel_edge_rate(const rig_config_t *cfg)
{
    uint32_t total_mhz = 0;
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        const rig_chan_cfg_t *c = &cfg->ch[i];
        if (c->mode == RIG_MODE_TONE) total_mhz += 2 * c->f0_mhz;
        else if (c->mode == RIG_MODE_FSK) total_mhz += 2 * (c->f0_mhz > c->f1_mhz ? c->f0_mhz : c->f1_mhz);
    }
    return (total_mhz + 999) / 1000;
}

uint32_t rig_config_load_pct(const rig_config_t *cfg)
{
    uint32_t timed = 0;
    for (uint8_t i = 0; i < RIG_NCH; i++) timed += cfg->ch[i].mode == RIG_MODE_TONE || cfg->ch[i].mode == RIG_MODE_FSK;
    uint64_t cycles = (uint64_t)rig_config_edge_rate(cfg) * (RIG_COST_EVENT_CYCLES + timed * RIG_COST_SCAN_CYCLES) +
                      (uint64_t)rig_config_channel_edge_rate(cfg) * RIG_COST_CHANNEL_CYCLES;
    return (uint32_t)((cycles * 100 + RIG_CPU_HZ - 1) / RIG_CPU_HZ);
}

const char *rig_config_validate(const rig_config_t *cfg)
{
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        const char *e = rig_chan_validate(&cfg->ch[i]);
        if (e) return e;
    }
    if (cfg->autostart > 1) return "autostart";
    if (rig_config_load_pct(cfg) > RIG_MAX_LOAD_PCT) return "load";
    return 0;
}

uint16_t rig_crc16(const uint8_t *p, uint16_t n)
{
    uint16_t crc = 0xFFFF;
    while (n--) {
        crc = (uint16_t)(crc ^ ((uint16_t)(*p++) << 8));
        for (uint8_t b = 0; b < 8; b++) {
            uint16_t top = crc & 0x8000u;
            crc = (uint16_t)(crc << 1);
            if (top) crc ^= 0x1021u;
        }
    }
    return crc;
}

static uint8_t *put32(uint8_t *p, uint32_t v)
{
    for (uint8_t k = 0; k < 4; k++) *p++ = (uint8_t)(v >> (8 * k));
    return p;
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

void rig_config_serialize(const rig_config_t *cfg, uint8_t out[RIG_EE_SIZE])
{
    uint8_t *p = out;
    *p++ = 'O';
    *p++ = 'J';
    *p++ = RIG_EE_VERSION;
    *p++ = RIG_EE_SIZE;
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        const rig_chan_cfg_t *c = &cfg->ch[i];
        *p++ = c->mode;
        *p++ = c->framing;
        *p++ = c->id_bits;
        *p++ = (uint8_t)c->id;
        *p++ = (uint8_t)(c->id >> 8);
        p = put32(p, c->f0_mhz);
        p = put32(p, c->f1_mhz);
        p = put32(p, c->rate_mhz);
    }
    *p++ = cfg->autostart;
    uint16_t crc = rig_crc16(out, (uint16_t)(p - out));
    *p++ = (uint8_t)crc;
    *p++ = (uint8_t)(crc >> 8);
}

int rig_config_deserialize(const uint8_t in[RIG_EE_SIZE], rig_config_t *cfg)
{
    uint8_t blank = 1;
    for (uint16_t k = 0; k < RIG_EE_SIZE; k++) blank &= (in[k] == 0xFF);
    if (blank) return -1;
    if (in[0] != 'O' || in[1] != 'J' || in[2] != RIG_EE_VERSION || in[3] != RIG_EE_SIZE) return -2;
    uint16_t crc = rig_crc16(in, RIG_EE_SIZE - 2);
    if (in[RIG_EE_SIZE - 2] != (uint8_t)crc || in[RIG_EE_SIZE - 1] != (uint8_t)(crc >> 8)) return -3;
    rig_config_t tmp;
    const uint8_t *p = in + 4;
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        rig_chan_cfg_t *c = &tmp.ch[i];
        c->mode = p[0];
        c->framing = p[1];
        c->id_bits = p[2];
        c->id = (uint16_t)(p[3] | (p[4] << 8));
        c->f0_mhz = get32(p + 5);
        c->f1_mhz = get32(p + 9);
        c->rate_mhz = get32(p + 13);
        p += RIG_EE_CHAN_BYTES;
    }
    tmp.autostart = *p;
    if (rig_config_validate(&tmp)) return -4;
    *cfg = tmp;
    return 0;
}
