/* In-memory HAL for host-tier tests: EEPROM array, captured responses, recorded apply() calls. */
#ifndef HOST_HAL_H
#define HOST_HAL_H
#include <string.h>

#include "rig_cmd.h"

typedef struct {
    uint8_t ee[1024];
    char out[8192];
    size_t out_len;
    unsigned applies, lines;
    uint8_t last_running;
    uint32_t now_ms;
    int ee_fail;
} host_ctx_t;

static void h_apply(void *c, const rig_config_t *cfg, uint8_t running)
{
    (void)cfg;
    ((host_ctx_t *)c)->applies++;
    ((host_ctx_t *)c)->last_running = running;
}
static int h_ee_read(void *c, uint8_t *buf, uint16_t n)
{
    if (((host_ctx_t *)c)->ee_fail) return -1;
    memcpy(buf, ((host_ctx_t *)c)->ee, n);
    return 0;
}
static int h_ee_write(void *c, const uint8_t *buf, uint16_t n)
{
    if (((host_ctx_t *)c)->ee_fail) return -1;
    memcpy(((host_ctx_t *)c)->ee, buf, n);
    return 0;
}
static uint32_t h_uptime(void *c) { return ((host_ctx_t *)c)->now_ms; }
static void h_write(void *c, const char *s, uint16_t n)
{
    host_ctx_t *h = c;
    for (uint16_t k = 0; k < n; k++) {
        if (s[k] == '\n') h->lines++;
        if (h->out_len + 1 < sizeof h->out) h->out[h->out_len++] = s[k];
    }
    h->out[h->out_len] = 0;
}
static const char *const HOST_PINS[RIG_NCH] = {"D2", "D3", "D4", "D5", "D6", "D7"};

static void host_hal(host_ctx_t *h, rig_hal_t *hal)
{
    memset(h, 0, sizeof *h);
    memset(h->ee, 0xFF, sizeof h->ee);
    hal->ctx = h;
    hal->apply = h_apply;
    hal->ee_read = h_ee_read;
    hal->ee_write = h_ee_write;
    hal->uptime_ms = h_uptime;
    hal->write = h_write;
    hal->mcu = "host";
    hal->f_cpu = 16000000UL;
    hal->pin_names = HOST_PINS;
    hal->stack_free = 0;
    hal->late_edges = 0;
    hal->late_max_ticks = 0;
}
#endif
