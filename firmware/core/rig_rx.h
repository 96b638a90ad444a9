/* Receive buffer of the rig's UART with exact line accounting. Portable C, header only (the AVR
 * layer inlines it into its receive interrupt; the host tier tests it).
 *
 * The protocol promises exactly one answer per non-blank line (docs/rig-protocol.md). A host that
 * sends faster than the rig answers (an answer is often longer than its command, and it goes out
 * at the same baud rate) fills the buffer, and bytes that do not fit are dropped. Dropping a line
 * terminator must not merge two lines (one answer for two, and the next command mis-answered), so
 * the producer keeps counting lines while it drops:
 *  - a line that loses any byte (buffer full, or a UART data-overrun / framing error) is answered
 *    once "ERR overrun" and not executed; reception resynchronises at its terminator;
 *  - lost lines are recorded in order as a two-byte marker entry (RIG_RX_LOST, info) meaning
 *    "the line being assembled ends here, lost (answered if it, or its dropped part `info &
 *    RIG_RX_FIRST_NB`, was non-blank); then `info & 0x7F` more lost non-blank lines". The
 *    consumer (rig_lost) knows the stored part of the line, the producer only sees the dropped
 *    bytes, so neither has to scan anything: the producer's work per byte is a few instructions.
 * Limits: a lost line of only spaces/tabs gets no answer even if it was longer than RIG_LINE_MAX
 * (it would have been answered ERR overlong); a UART error inside an otherwise blank line gets
 * none either. Input bytes >= 0x80 are stored as 0x80 (still binary to rig_feed), so the marker
 * value 0xFF never occurs as data.
 *
 * A host that never has more than RIG_RX_SIZE bytes of unanswered command lines outstanding never
 * loses a line (credit flow control; occjax.rig.Rig.pipeline).
 *
 * Concurrency: rig_rx_put() runs in interrupts; rig_rx_get() in the main loop
 * with interrupts disabled. head/tail are free-running 8-bit counters. */
#ifndef RIG_RX_H
#define RIG_RX_H
#include <stdint.h>

#define RIG_RX_SIZE 128u /* power of two, <= 128 (8-bit free-running counters) */
#define RIG_RX_LOST 0xFFu
#define RIG_RX_FIRST_NB 0x80u /* info bit: the dropped part of the first lost line was non-blank */

/* flags (all zero on the fast path) */
#define RIG_RX_DROP 0x01u   /* the line being received lost a byte: the rest is dropped up to its terminator */
#define RIG_RX_DNB 0x02u    /* its dropped part holds a non-blank byte */
#define RIG_RX_MARK 0x04u   /* a marker is due (it follows everything in buf) */
#define RIG_RX_MFIRST 0x08u /* the due marker's first line had a non-blank dropped part */

typedef struct {
    uint8_t buf[RIG_RX_SIZE];
    uint8_t head, tail; /* count = head - tail (mod 256) */
    uint8_t flags;
    uint8_t more; /* the due marker's further lost non-blank lines (saturating at 255) */
} rig_rx_t;

static inline uint8_t rig_rx_room(const rig_rx_t *q) { return (uint8_t)(RIG_RX_SIZE - (uint8_t)(q->head - q->tail)); }

static inline void rig_rx_push(rig_rx_t *q, uint8_t c)
{
    q->buf[q->head & (RIG_RX_SIZE - 1)] = c;
    q->head++;
}

/* The due marker's info byte; clears what it reports (a remainder keeps the marker due). */
static inline uint8_t rig_rx_take_marker(rig_rx_t *q)
{
    uint8_t n = q->more > 0x7F ? 0x7F : q->more;
    uint8_t info = (uint8_t)(n | ((q->flags & RIG_RX_MFIRST) ? RIG_RX_FIRST_NB : 0));
    q->more = (uint8_t)(q->more - n);
    q->flags &= (uint8_t)~RIG_RX_MFIRST; /* a remainder has no first line of its own */
    if (!q->more) q->flags &= (uint8_t)~RIG_RX_MARK;
    return info;
}

/* Producer: one received byte; err != 0 when the UART flagged a data overrun or framing error.
 * Fast path (nothing dropped or owed, room): store the byte. */
static inline void rig_rx_put(rig_rx_t *q, uint8_t c, uint8_t err)
{
    uint8_t room = rig_rx_room(q);
    if (!(q->flags | err) && room) {
        rig_rx_push(q, c >= 0x80 ? 0x80 : c);
        return;
    }
    if ((q->flags & RIG_RX_MARK) && room >= 2) { /* the due marker goes in first */
        uint8_t info = rig_rx_take_marker(q);
        rig_rx_push(q, RIG_RX_LOST);
        rig_rx_push(q, info);
        if (!(q->flags | err) && room >= 3) { /* caught up, and room for c too */
            rig_rx_push(q, c >= 0x80 ? 0x80 : c);
            return;
        }
    }
    uint8_t f = q->flags;
    if (err) f |= RIG_RX_DROP; /* a byte was lost before this one, or this one is garbled */
    if (c == '\r' || c == '\n') { /* the end of a lost line (or of a line whose terminator is lost) */
        if (!(f & RIG_RX_MARK)) {
            f |= RIG_RX_MARK | ((f & RIG_RX_DNB) ? RIG_RX_MFIRST : 0);
            q->more = 0;
        } else if ((f & RIG_RX_DNB) && q->more != 255) {
            q->more++;
        }
        f &= (uint8_t)~(RIG_RX_DROP | RIG_RX_DNB);
    } else {
        f |= RIG_RX_DROP;
        if (c != ' ' && c != '\t') f |= RIG_RX_DNB;
    }
    q->flags = f;
}

/* From an interrupt that must stay lean: the fast path only; 0 when the byte needs rig_rx_put
 * (the AVR edge interrupt then leaves it in the UART for the RX interrupt). */
static inline uint8_t rig_rx_fast_ok(const rig_rx_t *q) { return !q->flags && rig_rx_room(q); }

/* Consumer: 0 when there is nothing; 1 and a byte in *c; 2 and a marker's info byte in *c (feed
 * it to rig_lost()). */
static inline uint8_t rig_rx_get(rig_rx_t *q, uint8_t *c)
{
    if (q->head != q->tail) {
        uint8_t b = q->buf[q->tail & (RIG_RX_SIZE - 1)];
        q->tail++;
        if (b != RIG_RX_LOST) {
            *c = b;
            return 1;
        }
        *c = q->buf[q->tail & (RIG_RX_SIZE - 1)]; /* pushed together with the marker */
        q->tail++;
        return 2;
    }
    if (q->flags & RIG_RX_MARK) { /* nothing buffered: the due marker is next */
        *c = rig_rx_take_marker(q);
        return 2;
    }
    return 0;
}

static inline void rig_rx_init(rig_rx_t *q)
{
    q->head = q->tail = 0;
    q->flags = 0;
    q->more = 0;
}

#endif
