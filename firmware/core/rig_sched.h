/* Symbol scheduler: the edge times of every LED channel, in Timer1 ticks (RIG_TICK_HZ).
 *
 * Time is a wrapping 32-bit tick count plus a 16-bit fraction per deadline, so every half-period
 * and symbol period is exact to 2**-16 tick on average (frequency error ~1e-9, not the 0.5 us tick).
 * Waveform of a channel:
 *   fsk : at every symbol boundary the pin is driven high (a rising edge if it was low) and the
 *         subcarrier of the new symbol restarts, toggling every half-period after the boundary;
 *         boundaries fall at t0 + k / rate exactly, packet symbol 0 at t0.
 *   tone: toggles every half-period of f0 from t0 (rising at t0).
 *   on/off: constant high / low, no events.
 * Usage (ISR): output next_mask at next_t, then rig_sched_advance(). All pure computation.
 * Hot path: every pending event lies within one half-period (<= 10000 ticks) of now, so events
 * are ordered by 16-bit wrapping differences (cheap on AVR). */
#ifndef RIG_SCHED_H
#define RIG_SCHED_H
#include <stdint.h>

#include "rig_config.h"
#include "rig_packet.h"

typedef struct {
    uint32_t ticks;
    uint16_t frac; /* 2**-16 tick */
} rig_dur_t;

typedef struct {
    uint8_t mode;
    uint8_t level; /* current pin level */
    uint8_t sym;   /* current symbol */
    uint8_t sym_index;
    uint8_t pkt_len;
    uint8_t pkt[RIG_PACKET_BYTES];
    rig_dur_t half[2];    /* half-period of symbol 0 / 1 (tone: half[0]) */
    rig_dur_t sym_period; /* 1 / rate */
    rig_dur_t edge;       /* next toggle */
    rig_dur_t boundary;   /* next symbol boundary (fsk) */
    uint32_t nt;          /* tick of this channel's next event: min(edge, boundary) */
    uint8_t nt_boundary;  /* that event is a symbol boundary */
    uint8_t nt_toggle;    /* that event toggles the pin */
} rig_chan_sched_t;

typedef struct {
    rig_chan_sched_t ch[RIG_NCH];
    uint32_t next_t;   /* tick of the next event */
    uint8_t next_mask; /* channels whose pin toggles at next_t (bit i = channel i) */
    uint8_t due_mask;  /* channels with an event at next_t (a boundary may not toggle) */
    uint8_t timed;     /* channels with events (tone, fsk) */
    uint8_t static_high; /* channels held high (mode on) */
} rig_sched_t;

/* Durations from a frequency: half-period = RIG_TICK_HZ / (2 f); symbol period = RIG_TICK_HZ / rate. */
rig_dur_t rig_half_period(uint32_t f_mhz);
rig_dur_t rig_symbol_period(uint32_t rate_mhz);

/* Build the schedule of a (valid) configuration, starting at tick t0. Pins of timed channels start
 * low and rise at t0; next_t/next_mask hold the first event. Costs 64-bit divisions: call it
 * outside interrupt context. */
void rig_sched_init(rig_sched_t *s, const rig_config_t *cfg, uint32_t t0);
/* Shift all deadlines by dt ticks (to rebase a schedule built ahead of time). */
void rig_sched_shift(rig_sched_t *s, uint32_t dt);
/* Commit the events at next_t (levels, deadlines, symbols) and compute the next event.
 * RIG_SCHED_INLINE lets a platform build rig_sched.c into its interrupt code (the AVR layer
 * includes it so the producer loop has no call overhead); empty by default. */
#ifndef RIG_SCHED_INLINE
#define RIG_SCHED_INLINE
#endif
RIG_SCHED_INLINE void rig_sched_advance(rig_sched_t *s);
/* Levels bit mask of all channels (bit i = channel i). */
uint8_t rig_sched_levels(const rig_sched_t *s);

#endif
