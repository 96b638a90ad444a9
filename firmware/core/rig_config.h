/* Rig configuration: per-channel modes, line-code parameters and their validation.
 * Portable C (no AVR headers). Frequencies and rates are stored in millihertz (mHz). */
#ifndef RIG_CONFIG_H
#define RIG_CONFIG_H
#include <stdint.h>

#define RIG_NCH 6                 /* LED channels (Arduino D2..D7 = PD2..PD7) */
#define RIG_TICK_HZ 2000000UL     /* scheduler tick: F_CPU / 8 (Timer1, prescaler 8) */
#define RIG_F_MIN_MHZ 100000UL    /* 100 Hz */
#define RIG_F_MAX_MHZ 10000000UL  /* 10 kHz */
#define RIG_RATE_MIN_MHZ 1000UL   /* 1 symbol/s */
#define RIG_RATE_MAX_MHZ 60000UL  /* 60 symbols/s */
#define RIG_MAX_ID_BITS 16
/* CPU cost model of the AVR scheduler, measured under simavr (docs/firmware.md): a distinct edge
 * time costs ~410 cycles (interrupts, the 12 us pre-edge spin, queueing) plus ~25 per timed channel
 * (the next-event search), and each channel toggling at it ~105 more. The constants carry a margin;
 * a configuration is accepted when the estimated worst-case load (every channel on its faster
 * subcarrier) stays within RIG_MAX_LOAD_PCT of the 16 MHz CPU. */
#define RIG_COST_EVENT_CYCLES 440UL
#define RIG_COST_SCAN_CYCLES 35UL
#define RIG_COST_CHANNEL_CYCLES 115UL
#define RIG_CPU_HZ 16000000UL
#define RIG_MAX_LOAD_PCT 88UL

enum { RIG_MODE_OFF = 0, RIG_MODE_ON = 1, RIG_MODE_TONE = 2, RIG_MODE_FSK = 3 };
enum { RIG_FRAMING_PAPER = 0, RIG_FRAMING_ROBUST = 1 };

typedef struct {
    uint8_t mode;      /* RIG_MODE_* */
    uint8_t framing;   /* RIG_FRAMING_* */
    uint8_t id_bits;   /* 1..16 */
    uint16_t id;       /* < 2**id_bits */
    uint32_t f0_mhz;   /* symbol 0 subcarrier; the tone frequency in tone mode */
    uint32_t f1_mhz;   /* symbol 1 subcarrier */
    uint32_t rate_mhz; /* symbols per second, in mHz */
} rig_chan_cfg_t;

typedef struct {
    rig_chan_cfg_t ch[RIG_NCH];
    uint8_t autostart; /* start emitting at power-up (stored by SAVE) */
} rig_config_t;

void rig_config_defaults(rig_config_t *cfg);
/* NULL when valid, else a short reason token ("range-f0", "id-bits", "load", ...). */
const char *rig_chan_validate(const rig_chan_cfg_t *c);
const char *rig_config_validate(const rig_config_t *cfg);
/* Upper bound on distinct edge times per second of the configuration. */
uint32_t rig_config_edge_rate(const rig_config_t *cfg);
/* Upper bound on channel edges per second (sum over toggling channels). */
uint32_t rig_config_channel_edge_rate(const rig_config_t *cfg);
/* Estimated scheduler CPU load in percent (the cost model above). */
uint32_t rig_config_load_pct(const rig_config_t *cfg);

/* EEPROM image: "OJ", version, length, channels, autostart, CRC-16/CCITT. */
#define RIG_EE_VERSION 1
#define RIG_EE_CHAN_BYTES 17
#define RIG_EE_SIZE (4 + RIG_NCH * RIG_EE_CHAN_BYTES + 1 + 2)
void rig_config_serialize(const rig_config_t *cfg, uint8_t out[RIG_EE_SIZE]);
/* 0 on success; else -1 blank (erased), -2 bad magic/version, -3 CRC, -4 invalid field.
 * *cfg is written only on success. */
int rig_config_deserialize(const uint8_t in[RIG_EE_SIZE], rig_config_t *cfg);
uint16_t rig_crc16(const uint8_t *p, uint16_t n);

#endif
