/* AVR layer of the rig: ATmega328P at 16 MHz (Arduino Uno/Nano). Timers, UART, pins, EEPROM.
 *
 * LED channels 0..5 are Arduino D2..D7 (PD2..PD7); PD0/PD1 are the UART (115200 8N1, U2X).
 * Timer1 runs free at F_CPU/8 = 2 MHz (the scheduler tick).
 *
 * Edges go through a queue of upcoming (tick, toggle mask) events:
 *  - consumer: the compare-A interrupt fires PRE_TICKS before the head event, spins on TCNT1 to
 *    the exact tick and toggles every pin of that event with one write to PIND, so edges land
 *    within a few cycles of their tick whatever the interrupt latency was (UART RX and Timer1
 *    overflow ISRs are shorter than PRE_TICKS). Events nearer than PRE + MARGIN are served in the
 *    same invocation.
 *  - producer: the consumer then wakes the compare-B interrupt, which refills the queue with the
 *    portable scheduler (rig_sched_advance) with interrupts enabled from its first instruction
 *    (ISR_NOBLOCK) to its last, so the next compare (and the UART) preempt it. The scheduler cost therefore never delays an edge; only the average load
 *    matters (bounded by the configuration check, rig_config_load_pct). PB5 (D13) is high while
 *    either works: a CPU-load probe. */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>

#include "rig_cmd.h"
#include "rig_rx.h"
/* the scheduler is compiled into this file so the producer ISR inlines it (no per-event call) */
#define RIG_SCHED_INLINE static inline __attribute__((always_inline))
#include "rig_sched.c"

#define LED_SHIFT 2
#define LED_MASK (0x3Fu << LED_SHIFT)
#define PRE_TICKS 24   /* compare fires 12 us before the edge */
#define MARGIN_TICKS 8 /* an edge nearer than PRE+MARGIN is served in the same ISR */
#define START_DELAY_TICKS 4000u /* 2 ms from START to the first edge */
#define LATE_TICKS 4 /* an edge output more than 2 us after its tick counts as late */
#define QN 16 /* event queue (power of two) */

static volatile rig_sched_t g_sched;
static volatile uint32_t g_ovf; /* Timer1 overflows: upper bits of the tick clock */
static rig_rx_t g_rx; /* written by the RX interrupt, read by the main loop under cli */
static volatile uint16_t q_t[QN];
static volatile uint8_t q_m[QN];
static volatile uint8_t q_head, q_tail; /* free-running counters: count = head - tail */
static volatile uint8_t producing, armed;
static volatile uint16_t underruns;
static volatile uint32_t late_edges; /* edges whose spin began after their tick */
static volatile int16_t late_max;   /* worst lateness seen, ticks */
static rig_t g_rig;

/* Received bytes go into the line-accounting buffer (core/rig_rx.h): a full buffer or a UART
 * data overrun / framing error costs the line it hits one "ERR overrun", never a merged line. */
#define UART_ERR (_BV(DOR0) | _BV(FE0))

ISR(USART_RX_vect)
{
    uint8_t st = UCSR0A;
    uint8_t c = UDR0;
    rig_rx_put(&g_rx, c, (uint8_t)(st & UART_ERR));
}

/* From the edge consumer (interrupts disabled): take a byte only on the fast path; otherwise
 * (buffer full, dropping, UART error) it waits in the UART for the RX interrupt. Not inlined: the
 * consumer saves the call-clobbered registers anyway, and an inlined body changes the block
 * layout of its chained-edge loop (measured: +3 cycles per chained edge, one tick late in the
 * odd-frequencies case). */
static void __attribute__((noinline)) rx_poll(void)
{
    if ((UCSR0A & UART_ERR) || !rig_rx_fast_ok(&g_rx)) return;
    uint8_t c = UDR0;
    rig_rx_push(&g_rx, c >= 0x80 ? 0x80 : c);
}

/* Push the scheduler's next event and advance it (producer side). An event less than
 * MERGE_TICKS after the last queued one joins it (one PIND write): the consumer needs ~3.3 us
 * between two writes, so merging bounds the timing error of near-coincident edges of different
 * channels to ~MERGE_TICKS/2..MERGE_TICKS instead of the loop time. The last queued event may be
 * the one the consumer is armed for: only its mask changes, under cli. */
#define MERGE_TICKS 4
static inline void q_push(rig_sched_t *s)
{
    uint16_t t = (uint16_t)s->next_t;
    uint8_t m = (uint8_t)(s->next_mask << LED_SHIFT);
    uint8_t sreg = SREG;
    cli();
    uint8_t h = q_head;
    uint8_t last = (uint8_t)((h - 1) & (QN - 1));
    if (h != q_tail && (uint16_t)(t - q_t[last]) < MERGE_TICKS) {
        q_m[last] ^= m;
    } else {
        q_t[h & (QN - 1)] = t;
        q_m[h & (QN - 1)] = m;
        q_head = (uint8_t)(h + 1);
    }
    SREG = sreg;
    rig_sched_advance(s);
}

/* Arm the compare for the queue head (interrupts disabled). */
static inline void q_arm(void)
{
    uint16_t tt = (uint16_t)(q_t[q_tail & (QN - 1)] - PRE_TICKS);
    if ((int16_t)(tt - TCNT1) < 4) tt = (uint16_t)(TCNT1 + 4); /* late: fire at once */
    OCR1A = tt; /* no TIFR1 write: the consumer re-arms itself if a stale flag fires it early */
    armed = 1;
}

/* Consumer: lean (no calls, few registers saved) so that it starts within PRE_TICKS even when
 * it had to wait for the UART RX ISR. */
ISR(TIMER1_COMPA_vect)
{
    PORTB |= _BV(PB5);
    {
        /* early (a stale compare flag): re-arm instead of spinning with interrupts off */
        uint16_t first = q_t[q_tail & (QN - 1)];
        if ((int16_t)(first - TCNT1) > PRE_TICKS + MARGIN_TICKS) {
            OCR1A = (uint16_t)(first - PRE_TICKS);
            if (!producing) PORTB &= (uint8_t)~_BV(PB5);
            return;
        }
    }
    /* the producer cannot run while the consumer does (interrupts are off): head and tail stay in
     * registers for the chain (saves ~6 cycles per chained edge) */
    uint8_t t = q_tail;
    const uint8_t head = q_head;
    for (;;) {
        uint16_t target = q_t[t & (QN - 1)];
        uint8_t m = q_m[t & (QN - 1)];
        int16_t late = (int16_t)(TCNT1 - target);
        if (late > late_max) late_max = late;
        if (late > LATE_TICKS) late_edges++;
        while ((int16_t)(TCNT1 - target) < 0) {
        }
        PIND = m; /* writing 1 to PINx toggles PORTx */
        if (head == ++t) { /* underrun: the producer re-arms */
            armed = 0;
            underruns++;
            break;
        }
        uint16_t next = q_t[t & (QN - 1)];
        if ((int16_t)(next - TCNT1) > PRE_TICKS + MARGIN_TICKS) {
            OCR1A = (uint16_t)(next - PRE_TICKS);
            break;
        }
        if (UCSR0A & _BV(RXC0)) rx_poll(); /* a burst of close edges never starves the UART */
    }
    q_tail = t;
    if (!producing && (uint8_t)(q_head - q_tail) <= QN / 2) { /* wake the producer (compare B) */
        producing = 1; /* set here, so the producer is never woken twice */
        /* no TIFR1 write: a stale OCF1B only wakes the producer at once, which is what we want
         * (and a TIFR1 write is the one access that could disturb the overflow flag) */
        OCR1B = (uint16_t)(TCNT1 + 2);
        TIMSK1 |= _BV(OCIE1B);
    }
    if (!producing) PORTB &= (uint8_t)~_BV(PB5); /* else the producer keeps PB5 high */
}

/* Producer: refills the queue with interrupts enabled from its first instruction (ISR_NOBLOCK:
 * its register saving does not delay the consumer), and leaves with interrupts enabled too. */
ISR(TIMER1_COMPB_vect, ISR_NOBLOCK)
{
    TIMSK1 &= (uint8_t)~_BV(OCIE1B);
    PORTB |= _BV(PB5);
    rig_sched_t *s = (rig_sched_t *)&g_sched;
    while ((uint8_t)(q_head - q_tail) < QN) {
        q_push(s);
        if (!armed) {
            cli();
            q_arm();
            sei();
        }
    }
    PORTB &= (uint8_t)~_BV(PB5);
    producing = 0;
}

ISR(TIMER1_OVF_vect) { g_ovf++; }

/* 48-bit tick clock (2 MHz). */
static uint64_t ticks_now(void)
{
    uint8_t sreg = SREG;
    cli();
    uint32_t hi = g_ovf;
    uint16_t lo = TCNT1;
    if ((TIFR1 & _BV(TOV1)) && lo < 0x8000u) hi++;
    SREG = sreg;
    return ((uint64_t)hi << 16) | lo;
}

static void hal_apply(void *ctx, const rig_config_t *cfg, uint8_t running)
{
    (void)ctx;
    TIMSK1 &= (uint8_t)~(_BV(OCIE1A) | _BV(OCIE1B)); /* no edges while the schedule is rebuilt */
    producing = 0; /* (no ISR can be active while the main loop runs this) */
    armed = 0;
    PORTB &= (uint8_t)~_BV(PB5);
    PORTD &= (uint8_t)~LED_MASK;
    if (!running) return;
    rig_sched_t *s = (rig_sched_t *)&g_sched;
    rig_sched_init(s, cfg, 0); /* 64-bit divisions: done with the compare interrupt off */
    uint32_t t0 = (uint32_t)ticks_now() + START_DELAY_TICKS;
    rig_sched_shift(s, t0);
    PORTD = (uint8_t)((PORTD & ~LED_MASK) | (s->static_high << LED_SHIFT));
    if (s->timed) {
        q_head = q_tail = 0;
        late_max = -32768;
        while ((uint8_t)(q_head - q_tail) < QN) q_push(s);
        uint8_t sreg = SREG;
        cli();
        q_arm();
        SREG = sreg;
        TIMSK1 |= _BV(OCIE1A);
    }
}

static int hal_ee_read(void *ctx, uint8_t *buf, uint16_t n)
{
    (void)ctx;
    eeprom_read_block(buf, (const void *)0, n);
    return 0;
}

static int hal_ee_write(void *ctx, const uint8_t *buf, uint16_t n)
{
    (void)ctx;
    eeprom_update_block(buf, (void *)0, n);
    return 0;
}

static uint32_t hal_uptime_ms(void *ctx)
{
    (void)ctx;
    return (uint32_t)(ticks_now() / (RIG_TICK_HZ / 1000));
}

static void hal_write(void *ctx, const char *s, uint16_t n)
{
    (void)ctx;
    while (n--) {
        while (!(UCSR0A & _BV(UDRE0))) {
        }
        UDR0 = (uint8_t)*s++;
    }
}

/* Stack painting: RAM between the heap start and the stack is filled with 0xAA before main();
 * STATUS? reports how much of it was never touched (the low-water mark of free stack). */
extern uint8_t _end, __stack;
void paint_stack(void) __attribute__((naked, used, section(".init1")));
void paint_stack(void)
{
    __asm__ volatile("ldi r30, lo8(_end)\n\t"
                     "ldi r31, hi8(_end)\n\t"
                     "ldi r24, 0xAA\n\t"
                     "ldi r25, hi8(__stack)\n\t"
                     "1: st Z+, r24\n\t"
                     "cpi r30, lo8(__stack)\n\t"
                     "cpc r31, r25\n\t"
                     "brlo 1b\n\t" ::: "r24", "r25", "r30", "r31", "memory");
}

static uint16_t hal_stack_free(void *ctx)
{
    (void)ctx;
    const uint8_t *p = &_end;
    uint16_t n = 0;
    while (p < &__stack && *p == 0xAA) p++, n++;
    return n;
}

static uint32_t hal_late_edges(void *ctx)
{
    (void)ctx;
    uint8_t sreg = SREG;
    cli();
    uint32_t n = late_edges + underruns;
    SREG = sreg;
    return n;
}

static int16_t hal_late_max(void *ctx)
{
    (void)ctx;
    uint8_t sreg = SREG;
    cli();
    int16_t v = late_max;
    SREG = sreg;
    return v;
}

static const char *const PINS[RIG_NCH] = {"D2", "D3", "D4", "D5", "D6", "D7"};

int main(void)
{
    MCUSR = 0;
    wdt_disable();
    DDRD |= LED_MASK;
    DDRB |= _BV(PB5);
    /* INT0/INT1 share PD2/PD3 with LED channels 0/1. They stay disabled; their sense is set to
     * rising edge because with the reset default (low level) simavr polls the level every cycle,
     * which kept a sleeping simulated core from skipping ahead (no effect on the real chip). */
    EICRA = _BV(ISC01) | _BV(ISC00) | _BV(ISC11) | _BV(ISC10);
    PORTD &= (uint8_t)~LED_MASK;
    /* UART0: 115200 baud with U2X (UBRR 16 -> 117647 baud, -2.1%, the Arduino setting) */
    UCSR0A = _BV(U2X0);
    UBRR0 = 16;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    rig_rx_init(&g_rx);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    /* Timer1: normal mode written first, then compare value, then interrupts. */
    TCCR1A = 0;
    TCCR1B = _BV(CS11); /* clk/8 */
    OCR1A = 0;
    TIFR1 = _BV(TOV1) | _BV(OCF1A);
    TIMSK1 = _BV(TOIE1);
    sei();

    rig_hal_t hal = {0, hal_apply, hal_ee_read, hal_ee_write, hal_uptime_ms, hal_write, "atmega328p", F_CPU, PINS,
                     hal_stack_free, hal_late_edges, hal_late_max};
    rig_init(&g_rig, &hal);
    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        uint8_t c = 0;
        cli();
        uint8_t got = rig_rx_get(&g_rx, &c);
        if (!got) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
            continue;
        }
        sei();
        if (got == 1) rig_feed(&g_rig, c);
        else rig_lost(&g_rig, c);
    }
}
