#include "rig_packet.h"
#include "rig_config.h"

static void put(uint8_t out[RIG_PACKET_BYTES], uint8_t *n, uint8_t sym)
{
    if (sym) out[*n >> 3] |= (uint8_t)(1u << (*n & 7));
    (*n)++;
}

uint8_t rig_packet_build(uint16_t id, uint8_t id_bits, uint8_t framing, uint8_t out[RIG_PACKET_BYTES])
{
    if (id_bits < 1 || id_bits > RIG_MAX_ID_BITS || framing > RIG_FRAMING_ROBUST) return 0;
    if (id_bits < 16 && id >= (1UL << id_bits)) return 0;
    for (uint8_t k = 0; k < RIG_PACKET_BYTES; k++) out[k] = 0;
    uint8_t n = 0, parity = 0;
    put(out, &n, 0);
    put(out, &n, 0);
    if (framing == RIG_FRAMING_ROBUST) {
        put(out, &n, 0);
        put(out, &n, 1);
    }
    for (int8_t b = (int8_t)(id_bits - 1); b >= 0; b--) {
        uint8_t bit = (uint8_t)((id >> b) & 1u);
        parity ^= bit;
        put(out, &n, bit);
        put(out, &n, (uint8_t)!bit);
    }
    if (framing == RIG_FRAMING_ROBUST) {
        put(out, &n, parity);
        put(out, &n, (uint8_t)!parity);
    }
    return n;
}
