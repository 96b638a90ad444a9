/* simavr harness for the rig firmware (links libsimavr).
 *
 * Runs build/avr/rig.elf on a simulated ATmega328P at 16 MHz, records every level change of the
 * LED pins PD2..PD7 and bridges the UART, with no fixed /tmp names (nothing like uart_pty):
 *   --script FILE   scripted session (deterministic, simulated time):
 *                     send TEXT   send TEXT + "\n", run until one response line arrives (or timeout)
 *                     raw HEX     send raw bytes, no wait
 *                     wait SEC    run SEC simulated seconds
 *                     reset       reset the MCU (EEPROM kept)
 *                   the UART transcript goes to --log (default stdout): "<cycle> > sent" / "<cycle> < received"
 *   --stdio         UART <-> stdin/stdout (give it a pty to talk to it with pyserial); paced to
 *                   --speed times real time (default 1; 0 = as fast as possible); exits at end of input
 *   --edges FILE    binary edge records, 10 bytes each: uint64 cycle (LE), uint8 pin, uint8 level;
 *                   pin 2..7 = PD2..PD7 (LED channels 0..5), pin 13 = PB5 (high while the scheduler ISR runs)
 *   --eeprom-in F / --eeprom-out F   EEPROM image (1 KiB) loaded at start / written at exit
 *   --max-time SEC  stop after SEC simulated seconds;  --summary FILE  JSON run summary (cycles,
 *                   wall time, speed, edges, UART bytes, avr_run() steps and how many were asleep)
 * The sleep callback is replaced (no usleep), and UART polling-sleep and console echo are off, so
 * the simulation runs as fast as the host allows. Pins are recorded on level change only (simavr
 * may notify the same level more than once). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_eeprom.h"
#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define F_CPU 16000000ULL
#define EE_SIZE 1024

static avr_t *avr;
static FILE *edges_f, *log_f;
static int8_t last_level[16] = {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1};
static unsigned long long n_edges, n_rx_bytes, n_tx_bytes, n_lines, n_steps, n_sleeps;
static avr_irq_t *uart_in;
static int xoff;
static uint8_t q[1 << 16];
static unsigned qh, qt; /* host -> MCU queue */
static char line[4096];
static size_t line_len;
static int stdio_mode;
static uint8_t outbuf[1 << 16];
static size_t out_len;
static volatile sig_atomic_t stop_flag;

static void on_signal(int sig) { (void)sig, stop_flag = 1; }

static void fast_sleep(avr_t *a, avr_cycle_count_t how_long) { (void)a, (void)how_long; }

static void pin_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    int pin = (int)(intptr_t)param;
    int8_t v = value ? 1 : 0;
    if (v == last_level[pin]) return;
    int first = last_level[pin] < 0;
    last_level[pin] = v;
    if (first && !v) return; /* initial low is not an edge */
    n_edges++;
    if (edges_f) {
        uint8_t rec[10];
        uint64_t c = avr->cycle;
        for (int k = 0; k < 8; k++) rec[k] = (uint8_t)(c >> (8 * k));
        rec[8] = (uint8_t)pin;
        rec[9] = (uint8_t)v;
        fwrite(rec, 1, sizeof rec, edges_f);
    }
}

static void pump(void)
{
    while (!xoff && qt != qh) {
        uint8_t b = q[qt];
        qt = (qt + 1) & (sizeof q - 1);
        n_tx_bytes++;
        avr_raise_irq(uart_in, b);
    }
}

static void xon_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)value, (void)param;
    xoff = 0;
    pump();
}

static void xoff_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)value, (void)param;
    xoff = 1;
}

static void uart_out_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)param;
    uint8_t c = (uint8_t)value;
    n_rx_bytes++;
    if (stdio_mode) {
        if (out_len < sizeof outbuf) outbuf[out_len++] = c;
        return;
    }
    if (c == '\n') {
        line[line_len] = 0;
        fprintf(log_f, "%llu < %s\n", (unsigned long long)avr->cycle, line);
        line_len = 0;
        n_lines++;
    } else if (line_len + 5 < sizeof line) {
        if (c >= 0x20 && c < 0x7F && c != '\\') line[line_len++] = (char)c;
        else line_len += (size_t)snprintf(line + line_len, 5, "\\x%02x", c);
    }
}

static void enqueue(const uint8_t *p, size_t n)
{
    for (size_t k = 0; k < n; k++) {
        unsigned h = (qh + 1) & (sizeof q - 1);
        if (h == qt) break;
        q[qh] = p[k];
        qh = h;
    }
    pump();
}

static int run_until(avr_cycle_count_t until, unsigned long long stop_lines)
{
    while (avr->cycle < until && n_lines < stop_lines) {
        n_steps++;
        n_sleeps += avr->state == cpu_Sleeping;
        int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(stderr, "rig_sim: MCU %s at cycle %llu, pc=0x%04x\n", st == cpu_Crashed ? "crashed" : "stopped",
                    (unsigned long long)avr->cycle, avr->pc);
            return -1;
        }
    }
    return 0;
}

static double wall_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int run_script(const char *path, double max_time)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        perror(path);
        return 2;
    }
    char buf[8192];
    int rc = 0, lineno = 0;
    avr_cycle_count_t limit = (avr_cycle_count_t)(max_time * (double)F_CPU);
    while (fgets(buf, sizeof buf, f) && rc == 0) {
        lineno++;
        size_t n = strlen(buf);
        while (n && (buf[n - 1] == '\n' || buf[n - 1] == '\r')) buf[--n] = 0;
        if (!n || buf[0] == '#') continue;
        if (!strncmp(buf, "send ", 5)) {
            fprintf(log_f, "%llu > %s\n", (unsigned long long)avr->cycle, buf + 5);
            unsigned long long want = n_lines + 1;
            enqueue((const uint8_t *)buf + 5, n - 5);
            enqueue((const uint8_t *)"\n", 1);
            avr_cycle_count_t deadline = avr->cycle + F_CPU; /* 1 s */
            if (deadline > limit) deadline = limit;
            if (run_until(deadline, want)) rc = 3;
            else if (n_lines < want) fprintf(log_f, "%llu ! TIMEOUT\n", (unsigned long long)avr->cycle);
        } else if (!strncmp(buf, "raw ", 4)) {
            uint8_t bytes[4096];
            size_t nb = 0;
            for (size_t k = 4; k + 1 < n && nb < sizeof bytes; k += 2) {
                int hi = hexval(buf[k]), lo = hexval(buf[k + 1]);
                if (hi < 0 || lo < 0) {
                    fprintf(stderr, "%s:%d: bad hex\n", path, lineno);
                    rc = 2;
                    break;
                }
                bytes[nb++] = (uint8_t)(hi << 4 | lo);
            }
            fprintf(log_f, "%llu > [raw %zu bytes]\n", (unsigned long long)avr->cycle, nb);
            enqueue(bytes, nb);
        } else if (!strncmp(buf, "wait ", 5)) {
            double s = atof(buf + 5);
            avr_cycle_count_t until = avr->cycle + (avr_cycle_count_t)(s * (double)F_CPU);
            if (until > limit) until = limit;
            if (run_until(until, ~0ULL)) rc = 3;
        } else if (!strcmp(buf, "reset")) {
            fprintf(log_f, "%llu ! RESET\n", (unsigned long long)avr->cycle);
            avr_reset(avr);
        } else {
            fprintf(stderr, "%s:%d: unknown script command: %s\n", path, lineno, buf);
            rc = 2;
        }
        if (avr->cycle >= limit) break;
    }
    fclose(f);
    return rc;
}

static int run_stdio(double speed, double max_time)
{
    int fl = fcntl(0, F_GETFL);
    fcntl(0, F_SETFL, fl | O_NONBLOCK);
    double w0 = wall_now();
    avr_cycle_count_t c0 = avr->cycle, limit = (avr_cycle_count_t)(max_time * (double)F_CPU);
    const avr_cycle_count_t chunk = F_CPU / 2000; /* 0.5 ms */
    int eof = 0;
    while (!eof && !stop_flag && avr->cycle < limit) {
        if (run_until(avr->cycle + chunk, ~0ULL)) return 3;
        if (out_len) {
            size_t off = 0;
            while (off < out_len) {
                ssize_t w = write(1, outbuf + off, out_len - off);
                if (w < 0 && errno == EINTR) continue;
                if (w < 0 && errno == EAGAIN) {
                    usleep(1000);
                    continue;
                }
                if (w <= 0) return 0;
                off += (size_t)w;
            }
            out_len = 0;
        }
        uint8_t buf[1024];
        ssize_t r = read(0, buf, sizeof buf);
        if (r > 0) enqueue(buf, (size_t)r);
        else if (r == 0 || (errno != EAGAIN && errno != EINTR)) eof = 1;
        if (speed > 0) {
            double ahead = (double)(avr->cycle - c0) / (double)F_CPU / speed - (wall_now() - w0);
            if (ahead > 0.001) {
                struct pollfd p = {0, POLLIN, 0};
                poll(&p, 1, (int)(ahead * 1000));
            }
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *elf = 0, *script = 0, *edges = 0, *logp = 0, *ee_in = 0, *ee_out = 0, *summary = 0;
    double speed = 1.0, max_time = 1e9;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : 0;
        if (!strcmp(a, "--script") && v) script = v, i++;
        else if (!strcmp(a, "--stdio")) stdio_mode = 1;
        else if (!strcmp(a, "--edges") && v) edges = v, i++;
        else if (!strcmp(a, "--log") && v) logp = v, i++;
        else if (!strcmp(a, "--eeprom-in") && v) ee_in = v, i++;
        else if (!strcmp(a, "--eeprom-out") && v) ee_out = v, i++;
        else if (!strcmp(a, "--summary") && v) summary = v, i++;
        else if (!strcmp(a, "--speed") && v) speed = atof(v), i++;
        else if (!strcmp(a, "--max-time") && v) max_time = atof(v), i++;
        else if (a[0] != '-' && !elf) elf = a;
        else {
            fprintf(stderr, "usage: %s FIRMWARE.elf (--script FILE | --stdio) [--edges FILE] [--log FILE] "
                            "[--eeprom-in F] [--eeprom-out F] [--speed X] [--max-time S] [--summary FILE]\n",
                    argv[0]);
            return 2;
        }
    }
    if (!elf || (!script) == (!stdio_mode)) {
        fprintf(stderr, "rig_sim: need FIRMWARE.elf and exactly one of --script FILE, --stdio\n");
        return 2;
    }
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) {
        fprintf(stderr, "rig_sim: cannot read %s\n", elf);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "rig_sim: simavr has no atmega328p\n");
        return 2;
    }
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &fw);
    avr->frequency = (uint32_t)F_CPU;
    avr->sleep = fast_sleep;
    /* simavr polls level-triggered INT0/INT1 (PD2/PD3 = LED channels 0/1) every cycle in its
     * "strict" mode, so a sleeping core advanced ~2 cycles per step: turn the polling off (the
     * firmware does not use INT0/INT1 and also sets them to edge sense) */
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);
    log_f = logp ? fopen(logp, "w") : stdout;
    if (!log_f) {
        perror(logp);
        return 2;
    }
    setvbuf(log_f, 0, _IOLBF, 0);
    if (edges && !(edges_f = fopen(edges, "wb"))) {
        perror(edges);
        return 2;
    }
    if (ee_in) {
        uint8_t ee[EE_SIZE];
        memset(ee, 0xFF, sizeof ee);
        FILE *f = fopen(ee_in, "rb");
        if (f) {
            size_t got = fread(ee, 1, sizeof ee, f);
            (void)got;
            fclose(f);
        }
        avr_eeprom_desc_t d = {ee, 0, EE_SIZE};
        avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
    }
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_cb, 0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), xon_cb, 0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), xoff_cb, 0);
    for (int pin = 2; pin < 8; pin++)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), pin), pin_cb, (void *)(intptr_t)pin);
    /* PB5 (Arduino D13) is the firmware's ISR-busy probe: recorded as pin 13 */
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 5), pin_cb, (void *)(intptr_t)13);

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    double w0 = wall_now();
    clock_t c0 = clock();
    int rc = script ? run_script(script, max_time) : run_stdio(speed, max_time);
    double wall = wall_now() - w0;
    double cpu = (double)(clock() - c0) / CLOCKS_PER_SEC;
    if (edges_f) fclose(edges_f);
    if (ee_out) {
        uint8_t ee[EE_SIZE];
        avr_eeprom_desc_t d = {ee, 0, EE_SIZE};
        avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
        FILE *f = fopen(ee_out, "wb");
        if (!f || fwrite(d.ee, 1, EE_SIZE, f) != EE_SIZE) rc = rc ? rc : 2;
        if (f) fclose(f);
    }
    double sim_s = (double)avr->cycle / (double)F_CPU;
    if (summary) {
        FILE *f = fopen(summary, "w");
        if (f) {
            fprintf(f,
                    "{\"cycles\": %llu, \"sim_s\": %.6f, \"wall_s\": %.6f, \"speed_x_realtime\": %.3f, "
                    "\"cpu_s\": %.6f, \"speed_x_realtime_cpu\": %.3f, "
                    "\"edges\": %llu, \"uart_rx_bytes\": %llu, \"uart_tx_bytes\": %llu, \"rc\": %d, "
                    "\"run_steps\": %llu, \"sleep_steps\": %llu}\n",
                    (unsigned long long)avr->cycle, sim_s, wall, wall > 0 ? sim_s / wall : 0.0, cpu,
                    cpu > 0 ? sim_s / cpu : 0.0, n_edges,
                    n_rx_bytes, n_tx_bytes, rc, n_steps, n_sleeps);
            fclose(f);
        }
    }
    if (log_f != stdout) fclose(log_f);
    return rc;
}
