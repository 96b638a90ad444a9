/* Host build of the rig core speaking the serial protocol on stdin/stdout (or a pty given as
 * stdin/stdout). No LEDs: apply() only records state. EEPROM kept in a file when --eeprom PATH.
 * Exits on end of input. Used to test occjax.rig without an MCU. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "rig_cmd.h"

static const char *ee_path;
static uint8_t ee_mem[RIG_EE_SIZE];
static struct timespec t_boot;
static const char *const PINS[RIG_NCH] = {"D2", "D3", "D4", "D5", "D6", "D7"};

static void apply(void *c, const rig_config_t *cfg, uint8_t running) { (void)c, (void)cfg, (void)running; }

static int ee_read(void *c, uint8_t *buf, uint16_t n)
{
    (void)c;
    memcpy(buf, ee_mem, n);
    return 0;
}

static int ee_write(void *c, const uint8_t *buf, uint16_t n)
{
    (void)c;
    memcpy(ee_mem, buf, n);
    if (ee_path) {
        FILE *f = fopen(ee_path, "wb");
        if (!f) return -1;
        size_t w = fwrite(ee_mem, 1, sizeof ee_mem, f);
        if (fclose(f) || w != sizeof ee_mem) return -1;
    }
    return 0;
}

static uint32_t uptime_ms(void *c)
{
    (void)c;
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint32_t)((t.tv_sec - t_boot.tv_sec) * 1000 + (t.tv_nsec - t_boot.tv_nsec) / 1000000);
}

static void out(void *c, const char *s, uint16_t n)
{
    (void)c;
    while (n) {
        ssize_t w = write(1, s, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) exit(0);
        s += w;
        n = (uint16_t)(n - w);
    }
}

int main(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--eeprom") && i + 1 < argc) ee_path = argv[++i];
        else {
            fprintf(stderr, "usage: %s [--eeprom FILE]\n", argv[0]);
            return 2;
        }
    }
    memset(ee_mem, 0xFF, sizeof ee_mem);
    if (ee_path) {
        FILE *f = fopen(ee_path, "rb");
        if (f) {
            if (fread(ee_mem, 1, sizeof ee_mem, f) != sizeof ee_mem) memset(ee_mem, 0xFF, sizeof ee_mem);
            fclose(f);
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t_boot);
    static rig_t r;
    rig_hal_t hal = {0, apply, ee_read, ee_write, uptime_ms, out, "host", 16000000UL, PINS, 0, 0, 0};
    rig_init(&r, &hal);
    uint8_t buf[256];
    for (;;) {
        ssize_t n = read(0, buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return 0;
        for (ssize_t k = 0; k < n; k++) rig_feed(&r, buf[k]);
    }
}
