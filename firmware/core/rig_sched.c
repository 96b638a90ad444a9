#include "rig_sched.h"

static rig_dur_t q16_to_dur(uint64_t q)
{
    rig_dur_t d;
    d.ticks = (uint32_t)(q >> 16);
    d.frac = (uint16_t)(q & 0xFFFFu);
    return d;
}

rig_dur_t rig_half_period(uint32_t f_mhz)
{
    /* ticks * 2**16 = RIG_TICK_HZ * 1000 * 2**16 / (2 f_mHz), rounded */
    uint64_t num = (uint64_t)RIG_TICK_HZ * 1000ULL * 65536ULL;
    uint64_t den = 2ULL * f_mhz;
    return q16_to_dur((num + den / 2) / den);
}

rig_dur_t rig_symbol_period(uint32_t rate_mhz)
{
    uint64_t num = (uint64_t)RIG_TICK_HZ * 1000ULL * 65536ULL;
    return q16_to_dur((num + rate_mhz / 2) / rate_mhz);
}

static inline void add(rig_dur_t *t, const rig_dur_t *d)
{
    uint32_t f = (uint32_t)t->frac + d->frac;
    t->frac = (uint16_t)f;
    t->ticks += d->ticks + (f >> 16);
}

static inline int32_t diff(uint32_t a, uint32_t b) { return (int32_t)(a - b); }

static inline void chan_update(rig_chan_sched_t *c)
{
    if (c->mode == RIG_MODE_FSK && diff(c->boundary.ticks, c->edge.ticks) <= 0) {
        c->nt = c->boundary.ticks;
        c->nt_boundary = 1;
        c->nt_toggle = (uint8_t)!c->level; /* the boundary drives the pin high */
    } else {
        c->nt = c->edge.ticks;
        c->nt_boundary = 0;
        c->nt_toggle = 1;
    }
}

static inline int16_t diff16(uint32_t a, uint32_t b) { return (int16_t)((uint16_t)a - (uint16_t)b); }

static inline void compute_next(rig_sched_t *s)
{
    uint8_t mask = 0, due = 0, bit = 1, timed = s->timed;
    uint32_t best = 0;
    const rig_chan_sched_t *c = s->ch;
    for (uint8_t i = 0; i < RIG_NCH; i++, c++, bit = (uint8_t)(bit << 1)) {
        if (!(timed & bit)) continue;
        int16_t d = due ? diff16(c->nt, best) : -1;
        if (d < 0) {
            best = c->nt;
            due = bit;
            mask = c->nt_toggle ? bit : 0;
        } else if (d == 0) {
            due |= bit;
            if (c->nt_toggle) mask |= bit;
        }
    }
    s->next_t = best;
    s->next_mask = mask;
    s->due_mask = due;
}

void rig_sched_init(rig_sched_t *s, const rig_config_t *cfg, uint32_t t0)
{
    s->timed = 0;
    s->static_high = 0;
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        const rig_chan_cfg_t *cc = &cfg->ch[i];
        rig_chan_sched_t *c = &s->ch[i];
        c->mode = cc->mode;
        c->level = (cc->mode == RIG_MODE_ON);
        c->sym = 0;
        c->pkt_len = 0;
        c->half[0] = rig_half_period(cc->f0_mhz);
        c->half[1] = rig_half_period(cc->f1_mhz);
        c->sym_period = rig_symbol_period(cc->rate_mhz);
        c->edge.ticks = t0;
        c->edge.frac = 0;
        c->boundary = c->edge;
        if (cc->mode == RIG_MODE_FSK) {
            c->pkt_len = rig_packet_build(cc->id, cc->id_bits, cc->framing, c->pkt);
            c->sym_index = (uint8_t)(c->pkt_len - 1); /* the boundary at t0 starts symbol 0 */
            add(&c->edge, &c->half[0]);               /* boundary first */
        }
        chan_update(c);
        if (cc->mode == RIG_MODE_ON) s->static_high |= (uint8_t)(1u << i);
        if (cc->mode == RIG_MODE_TONE || (cc->mode == RIG_MODE_FSK && c->pkt_len))
            s->timed |= (uint8_t)(1u << i);
    }
    compute_next(s);
}

void rig_sched_shift(rig_sched_t *s, uint32_t dt)
{
    for (uint8_t i = 0; i < RIG_NCH; i++) {
        s->ch[i].edge.ticks += dt;
        s->ch[i].boundary.ticks += dt;
        s->ch[i].nt += dt;
    }
    s->next_t += dt;
}

RIG_SCHED_INLINE void rig_sched_advance(rig_sched_t *s)
{
    uint8_t due = s->due_mask;
    rig_chan_sched_t *c = s->ch;
    for (; due; due >>= 1, c++) {
        if (!(due & 1u)) continue;
        if (c->nt_boundary) {
            c->sym_index = (uint8_t)(c->sym_index + 1 == c->pkt_len ? 0 : c->sym_index + 1);
            c->sym = rig_packet_symbol(c->pkt, c->sym_index);
            c->level = 1;
            c->edge = c->boundary;
            add(&c->edge, &c->half[c->sym]);
            add(&c->boundary, &c->sym_period);
        } else {
            c->level ^= 1u;
            add(&c->edge, &c->half[c->sym]);
        }
        chan_update(c);
    }
    compute_next(s);
}

uint8_t rig_sched_levels(const rig_sched_t *s)
{
    uint8_t m = 0;
    for (uint8_t i = 0; i < RIG_NCH; i++)
        if (s->ch[i].level) m |= (uint8_t)(1u << i);
    return m;
}
