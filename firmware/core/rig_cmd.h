/* Serial command protocol of the rig (docs/rig-protocol.md): a line assembler and a command
 * interpreter over a small hardware-abstraction interface. Portable C (no AVR headers).
 * Every non-empty input line gets exactly one response line, "OK ..." or "ERR <reason>". */
#ifndef RIG_CMD_H
#define RIG_CMD_H
#include <stdint.h>

#include "rig_config.h"

#define RIG_FW_VERSION "1.0.0"
#define RIG_PROTO_VERSION 1
#define RIG_LINE_MAX 96 /* longest accepted command line, excluding the terminator */
#define RIG_RESP_MAX 200 /* longest response line, newline included */

typedef struct {
    void *ctx;
    /* Make the outputs follow cfg: (re)start all channels in sync when running, else all LEDs off. */
    void (*apply)(void *ctx, const rig_config_t *cfg, uint8_t running);
    int (*ee_read)(void *ctx, uint8_t *buf, uint16_t n);        /* 0 on success */
    int (*ee_write)(void *ctx, const uint8_t *buf, uint16_t n); /* 0 on success */
    uint32_t (*uptime_ms)(void *ctx);
    void (*write)(void *ctx, const char *s, uint16_t n); /* response bytes */
    const char *mcu;                                       /* e.g. "atmega328p" */
    uint32_t f_cpu;
    const char *const *pin_names; /* RIG_NCH names, e.g. "D2" */
    uint16_t (*stack_free)(void *ctx); /* optional: bytes of stack never used since boot */
    uint32_t (*late_edges)(void *ctx); /* optional: edges output > 2 us after their tick */
    int16_t (*late_max_ticks)(void *ctx); /* optional: worst (edge output - tick) since START, ticks */
} rig_hal_t;

typedef struct {
    rig_config_t cfg;
    uint8_t running;
    uint16_t epoch; /* incremented at every (re)start of the outputs */
    uint32_t cmds, errs;
    int8_t boot_ee; /* rig_config_deserialize() result at boot */
    char line[RIG_LINE_MAX + 1];
    uint8_t len, overlong, binary;
    char out[24]; /* output chunk */
    uint8_t out_n, resp_len;
    rig_hal_t hal;
} rig_t;

/* Defaults, then the EEPROM configuration if valid (and autostart if it says so). */
void rig_init(rig_t *r, const rig_hal_t *hal);
/* Feed one received byte; a line terminator (CR or LF) executes the line and writes its response. */
void rig_feed(rig_t *r, uint8_t byte);
/* Received input was lost (a marker of core/rig_rx.h, info byte): the line being assembled ends
 * here and is answered "ERR overrun" if it was non-blank (its stored part, or its dropped part:
 * info & 0x80); then (info & 0x7F) more lines are answered "ERR overrun". */
void rig_lost(rig_t *r, uint8_t info);
/* Execute one command line (NUL-terminated, modified in place); the response goes out through
 * hal.write, without its newline (rig_feed adds it). Returns 1 for OK, 0 for ERR. */
uint8_t rig_execute(rig_t *r, char *line);

#endif
